# SPDX-License-Identifier: Apache-2.0
"""tracking.launch.py with the controller as a managed (lifecycle) node.

    ros2 launch mpc_tracker managed.launch.py [scenario:=circle] [params_file:=FILE]
                                              [autostart:=true]

The controller starts unconfigured (``lifecycle: true``). With ``autostart`` (the default)
this file configures it and activates it once it is inactive, through its lifecycle services,
as Nav2's lifecycle_manager would; with ``autostart:=false`` bring it up by hand:

    ros2 lifecycle set /controller configure
    ros2 lifecycle set /controller activate

In a Nav2 stack leave this file out and list ``controller`` in the lifecycle_manager's
``node_names`` with ``bond_timeout: 0.0`` (docs/nodes.md, "Managed lifecycle").
"""

import os

import launch_ros.events.lifecycle
from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.conditions import IfCondition
from launch.events import matches_action
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.event_handlers import OnStateTransition
from lifecycle_msgs.msg import Transition

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    """Simulator, path publisher and the managed controller; configure, then activate it."""
    default_params = os.path.join(
        get_package_share_directory("mpc_tracker"), "config", "params.yaml"
    )
    params_file = LaunchConfiguration("params_file")
    scenario = LaunchConfiguration("scenario")
    autostart = IfCondition(LaunchConfiguration("autostart"))
    controller = LifecycleNode(
        package="mpc_tracker", executable="controller", name="controller", namespace="",
        parameters=[params_file, {"lifecycle": True}], output="screen")
    configure = EmitEvent(condition=autostart, event=launch_ros.events.lifecycle.ChangeState(
        lifecycle_node_matcher=matches_action(controller),
        transition_id=Transition.TRANSITION_CONFIGURE))
    activate_when_inactive = RegisterEventHandler(condition=autostart, event_handler=(
        OnStateTransition(
            # After configure only: a deactivate by hand is not undone.
            target_lifecycle_node=controller, start_state="configuring", goal_state="inactive",
            entities=[EmitEvent(event=launch_ros.events.lifecycle.ChangeState(
                lifecycle_node_matcher=matches_action(controller),
                transition_id=Transition.TRANSITION_ACTIVATE))])))
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 parameter file for all nodes"),
        DeclareLaunchArgument("scenario", default_value="circle",
                              description="what path_publisher publishes"),
        DeclareLaunchArgument("autostart", default_value="true",
                              description="configure and activate the controller at start"),
        Node(package="mpc_tracker", executable="simulator", name="simulator",
             parameters=[params_file], output="screen"),
        Node(package="mpc_tracker", executable="path_publisher", name="path_publisher",
             parameters=[params_file, {"scenario": scenario}], output="screen"),
        controller,
        activate_when_inactive,
        configure,
    ])
