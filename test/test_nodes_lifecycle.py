# SPDX-License-Identifier: Apache-2.0
"""The managed controller (``lifecycle: true``) through its real lifecycle services, over DDS.

This test's node is the lifecycle client (lifecycle_msgs' GetState and ChangeState, as
``ros2 lifecycle`` and Nav2's lifecycle_manager call them); the installed controller and
simulator are processes of their own. Unconfigured the controller has only its parameters;
configure creates its topics but it stays silent and rejects FollowPath goals; activate drives
the simulated robot along the path; deactivate sends one stop command and then nothing;
cleanup removes its topics. A transition out of order is refused with one line, a bad
parameter fails configure, and the node answers on through both. Shutdown while active and
deactivate during a FollowPath goal (aborted) each send a stop command.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMessage
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_processes import ProcessGroup, RosProbe, installed_executable
from ros_rig import MESSAGES, PARAMS, ros_args

from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import COMMAND_VELOCITY, REFERENCE_PATH

TIMEOUT = 30.0  # s for any one reaction (2 shared cores; configure starts worker processes)
QUIET_ODOMETRY = 25  # odometry messages (0.5 s at 50 Hz) that must pass without a command


class Lifecycle:
    """The controller's lifecycle services, called from the probe."""

    def __init__(self, probe: RosProbe, node: str = "/controller") -> None:
        self.probe, self.node = probe, node

    def state(self) -> str:
        response = self.probe.call(GetState, f"{self.node}/get_state", GetState.Request())
        return response.current_state.label

    def change(self, transition_id: int = 0, label: str = "") -> bool:
        request = ChangeState.Request(transition=Transition(id=transition_id, label=label))
        response = self.probe.call(ChangeState, f"{self.node}/change_state", request,
                                   timeout=TIMEOUT)
        return response.success


def controller_entities(probe: RosProbe, topic: str, publishers: bool) -> list:
    """The controller node's publishers (or subscriptions) of ``topic``."""
    graph = probe.node
    found = (graph.get_publishers_info_by_topic(topic) if publishers
             else graph.get_subscriptions_info_by_topic(topic))
    return [info for info in found if info.node_name == "controller"]


def straight_path(length: float) -> Any:
    xs = np.arange(0.0, length + 1e-9, 0.5)
    return MESSAGES.path(0, "map", np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]))


def start_managed(processes: ProcessGroup, env: dict, simulator: bool = True,
                  **parameters: Any) -> None:
    processes.start("controller", [installed_executable("controller"), *ros_args(
        PARAMS, {"lifecycle": True, **parameters})], env)
    if simulator:
        processes.start("simulator", [installed_executable("simulator"), *ros_args(
            PARAMS, {"mode": "realtime", "rate": 50.0})], env)


def drive_managed(probe: RosProbe, processes: ProcessGroup, env: dict,
                  path_length: float | None = 60.0) -> tuple[Lifecycle, list[TwistStamped]]:
    """Start the managed controller and the simulator, and collect the controller's commands.

    With a ``path_length`` (m), a straight path of that length is published, latched: the
    controller takes it at configure. Returns the controller's lifecycle and the commands.
    """
    start_managed(processes, env)
    commands: list[TwistStamped] = probe.collect(
        TwistStamped, COMMAND_VELOCITY.name, qos_profile(COMMAND_VELOCITY.qos))
    if path_length is not None:
        path_publisher = probe.node.create_publisher(PathMessage, REFERENCE_PATH.name,
                                                     qos_profile(REFERENCE_PATH.qos))
        path_publisher.publish(straight_path(path_length))
    return Lifecycle(probe), commands


def assert_alive(processes: ProcessGroup) -> None:
    process = processes.processes["controller"]
    assert process.poll() is None, f"the controller exited:\n{processes.log('controller')}"


def test_configure_activate_deactivate_cleanup_drive_and_stop_the_robot(
        ros_probe, ros_processes, ros_local_env):
    probe = ros_probe
    lifecycle, commands = drive_managed(probe, ros_processes, ros_local_env)
    odometry: list[Odometry] = probe.collect(
        Odometry, "odom", QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))

    def quiet_for_odometry(what: str) -> None:
        """QUIET_ODOMETRY odometry messages pass and no command comes meanwhile."""
        sent, heard = len(commands), len(odometry)
        probe.wait_for(lambda: len(odometry) >= heard + QUIET_ODOMETRY, TIMEOUT,
                       f"{QUIET_ODOMETRY} odometry messages ({what})")
        assert len(commands) == sent, f"commands while {what}: {commands[sent:]}"

    # Unconfigured: parameters, no topics.
    assert lifecycle.state() == "unconfigured"
    response = probe.call(GetParameters, "/controller/get_parameters",
                          GetParameters.Request(names=["horizon_steps", "lifecycle"]))
    assert [v.integer_value for v in response.values[:1]] == [20]
    assert response.values[1].bool_value is True
    probe.wait_for(lambda: len(odometry) > 5, TIMEOUT, "the simulator's odometry")
    assert not controller_entities(probe, "/cmd_vel", publishers=True)
    assert not controller_entities(probe, "/odom", publishers=False)

    # configure: topics made, still silent; FollowPath goals rejected.
    assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == "inactive"
    probe.wait_for(lambda: controller_entities(probe, "/odom", publishers=False), TIMEOUT,
                   "the controller's odometry subscription")
    assert controller_entities(probe, "/cmd_vel", publishers=True)
    quiet_for_odometry("inactive")
    reject_a_goal_while_inactive(probe, ros_processes)

    # activate: the robot drives along the path.
    assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
    assert lifecycle.state() == "active"
    probe.wait_for(lambda: any(c.twist.linear.x > 0.5 for c in commands), TIMEOUT,
                   "moving commands")
    probe.wait_for(lambda: odometry[-1].pose.pose.position.x > 1.0, TIMEOUT,
                   "the robot 1 m along the path")
    assert abs(odometry[-1].pose.pose.position.y) < 0.1

    # deactivate: one stop command (the last one), then none.
    assert lifecycle.change(Transition.TRANSITION_DEACTIVATE)
    assert lifecycle.state() == "inactive"
    probe.wait_for(lambda: commands[-1].twist.linear.x == 0.0, TIMEOUT, "the stop command")
    stops = [c for c in commands if c.twist.linear.x == 0.0]
    assert len(stops) == 1, "the stop command came more than once"
    quiet_for_odometry("deactivated")
    assert "stopped: controller deactivated" in ros_processes.log("controller")

    # activate again: it drives on along the path it kept, from rest.
    moving_at = odometry[-1].pose.pose.position.x
    assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
    probe.wait_for(lambda: odometry[-1].pose.pose.position.x > moving_at + 0.5, TIMEOUT,
                   "the robot moving again")
    assert lifecycle.change(Transition.TRANSITION_DEACTIVATE)
    probe.wait_for(lambda: commands[-1].twist.linear.x == 0.0, TIMEOUT, "the second stop")

    # cleanup: its topics go; the node stays and answers.
    assert lifecycle.change(Transition.TRANSITION_CLEANUP)
    assert lifecycle.state() == "unconfigured"
    probe.wait_for(lambda: not controller_entities(probe, "/cmd_vel", publishers=True)
                   and not controller_entities(probe, "/odom", publishers=False),
                   TIMEOUT, "the controller's topics removed")
    quiet_for_odometry("cleaned up")
    assert_alive(ros_processes)


def reject_a_goal_while_inactive(probe: RosProbe, processes: ProcessGroup) -> None:
    """An inactive controller's FollowPath server rejects a goal and says why."""
    try:
        from nav2_msgs.action import FollowPath
    except ImportError:
        return  # no nav2_msgs: no FollowPath server to ask
    from rclpy.action import ActionClient

    from mpc_tracker.nodes.follow_path import REJECTION_LOG_PERIOD

    client = ActionClient(probe.node, FollowPath, "follow_path")
    probe.wait_for(lambda: client.wait_for_server(timeout_sec=0.1), TIMEOUT,
                   "the follow_path action server")
    goal = FollowPath.Goal(path=straight_path(10.0), controller_id="FollowPath")
    line = "FollowPath goal rejected: the controller is inactive"
    started = time.monotonic()
    for _ in range(4):  # a behaviour tree retrying: one line per REJECTION_LOG_PERIOD
        sent = probe.in_spin_thread(lambda: client.send_goal_async(goal))
        probe.wait_for(sent.done, TIMEOUT, "the goal's response")
        assert not sent.result().accepted
    probe.wait_for(lambda: line in processes.log("controller"), TIMEOUT, "the rejection's line")
    time.sleep(0.5)  # a line the log has not got yet would hide a missing throttle
    periods = int((time.monotonic() - started) / REJECTION_LOG_PERIOD)
    assert processes.log("controller").count(line) <= 1 + periods


def test_transitions_out_of_order_and_a_bad_parameter_fail_and_the_node_answers_on(
        ros_probe, ros_processes, ros_local_env):
    probe = ros_probe
    start_managed(ros_processes, ros_local_env, simulator=False,
                  reference_path_during_goal="sideways")
    lifecycle = Lifecycle(probe)
    assert lifecycle.state() == "unconfigured"

    # Out of order, by id (as Nav2's lifecycle_manager sends them) and by label.
    assert not lifecycle.change(Transition.TRANSITION_ACTIVATE)
    assert not lifecycle.change(label="deactivate")
    assert lifecycle.state() == "unconfigured"
    log = ros_processes.log("controller")
    assert ("lifecycle transition 'activate' (id 3) refused: not available in state "
            "'unconfigured' (available: configure, shutdown)") in log, log
    assert "lifecycle transition 'deactivate' refused" in log, log

    # A bad parameter: configure fails with one ERROR line, still unconfigured.
    assert not lifecycle.change(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == "unconfigured"
    log = ros_processes.log("controller")
    said = [line for line in log.splitlines() if "configure failed" in line]
    assert len(said) == 1 and "[ERROR]" in said[0], log
    assert "reference_path_during_goal: 'sideways' is not one of replace, ignore" in said[0]
    assert "Traceback" not in log
    assert not controller_entities(probe, "/cmd_vel", publishers=True)

    # Fixed through SetParameters, configure succeeds; configure again is out of order.
    request = SetParameters.Request(parameters=[
        Parameter("reference_path_during_goal", value="ignore").to_parameter_msg()])
    result = probe.call(SetParameters, "/controller/set_parameters", request)
    assert result.results[0].successful, result.results[0].reason
    assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == "inactive"
    assert not lifecycle.change(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.state() == "inactive"
    assert_alive(ros_processes)


def test_shutdown_while_active_sends_a_stop_command(
        ros_probe, ros_processes, ros_local_env):
    probe = ros_probe
    lifecycle, commands = drive_managed(probe, ros_processes, ros_local_env)
    assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
    probe.wait_for(lambda: any(c.twist.linear.x > 0.5 for c in commands), TIMEOUT,
                   "moving commands")
    assert lifecycle.change(label="shutdown")
    assert lifecycle.state() == "finalized"
    probe.wait_for(lambda: commands[-1].twist.linear.x == 0.0, TIMEOUT, "the stop command")
    probe.wait_for(lambda: not controller_entities(probe, "/cmd_vel", publishers=True),
                   TIMEOUT, "the command publisher removed")
    assert_alive(ros_processes)


def test_deactivate_aborts_a_running_goal_and_stops_the_robot(
        ros_probe, ros_processes, ros_local_env):
    pytest.importorskip("nav2_msgs.action")
    from action_msgs.msg import GoalStatus
    from nav2_msgs.action import FollowPath
    from rclpy.action import ActionClient

    probe = ros_probe
    lifecycle, commands = drive_managed(probe, ros_processes, ros_local_env, path_length=None)
    assert lifecycle.change(Transition.TRANSITION_CONFIGURE)
    assert lifecycle.change(Transition.TRANSITION_ACTIVATE)
    client = ActionClient(probe.node, FollowPath, "follow_path")
    probe.wait_for(lambda: client.wait_for_server(timeout_sec=0.1), TIMEOUT,
                   "the follow_path action server")
    goal = FollowPath.Goal(path=straight_path(60.0), controller_id="FollowPath")
    sent = probe.in_spin_thread(lambda: client.send_goal_async(goal))
    probe.wait_for(sent.done, TIMEOUT, "the goal's response")
    handle = sent.result()
    assert handle.accepted
    probe.wait_for(lambda: any(c.twist.linear.x > 0.5 for c in commands), TIMEOUT,
                   "moving commands")

    assert lifecycle.change(Transition.TRANSITION_DEACTIVATE)
    result = probe.in_spin_thread(handle.get_result_async)
    probe.wait_for(result.done, TIMEOUT, "the goal's result")
    response = result.result()
    assert response.status == GoalStatus.STATUS_ABORTED
    assert response.result.error_msg == "controller deactivated"
    probe.wait_for(lambda: commands[-1].twist.linear.x == 0.0, TIMEOUT, "the stop command")
    assert_alive(ros_processes)
