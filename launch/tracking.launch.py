# SPDX-License-Identifier: Apache-2.0
"""Simulator, path publisher and controller with the installed config/params.yaml.

    ros2 launch mpc_tracker tracking.launch.py [scenario:=circle] [params_file:=FILE]

Every node reads the same parameter file (its ``/**`` section); ``scenario`` picks what the
path publisher publishes (the default circle starts where the simulated robot starts, at the
origin heading east). Runs in real time (the simulator's ``mode`` in the file). For a
deterministic run faster than real time use ``mpc-tracker run --mode lockstep``.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from launch import LaunchDescription


def generate_launch_description() -> LaunchDescription:
    """The three nodes of a tracking run."""
    default_params = os.path.join(
        get_package_share_directory("mpc_tracker"), "config", "params.yaml"
    )
    params_file = LaunchConfiguration("params_file")
    scenario = LaunchConfiguration("scenario")
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="ROS 2 parameter file for all nodes"),
        DeclareLaunchArgument("scenario", default_value="circle",
                              description="what path_publisher publishes"),
        Node(package="mpc_tracker", executable="simulator", name="simulator",
             parameters=[params_file], output="screen"),
        Node(package="mpc_tracker", executable="path_publisher", name="path_publisher",
             parameters=[params_file, {"scenario": scenario}], output="screen"),
        Node(package="mpc_tracker", executable="controller", name="controller",
             parameters=[params_file], output="screen"),
    ])
