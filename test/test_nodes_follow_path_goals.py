# SPDX-License-Identifier: Apache-2.0
"""FollowPath goals that end truthfully, over DDS (real controller and simulator processes).

The races of issue 20, through the nodes: a goal's path is built in the controller's worker
process while odometry keeps coming, and each odometry answered on the previous path used to
end the new goal with the previous path's outcome. The goals here have paths of thousands of
poses, so that many odometry messages arrive during the build (before: the next goal came
back SUCCEEDED "goal reached" at the old goal, or ABORTED "robot is 50.00 m from the path").
Also: an empty path with no odometry is INVALID_PATH, a goal after a cancel ramps up from
the measured speed at the path profile's acceleration, and a reference_path message during a
goal replaces it or is ignored as ``reference_path_during_goal`` says, with a WARN line.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from ros_processes import RosProbe, installed_executable, ros_environment
from ros_rig import PARAMS, Nav2Side, line_path, nav2_side, ros_args, skip_without_nav2

skip_without_nav2()

from action_msgs.msg import GoalStatus  # noqa: E402
from nav2_msgs.action import FollowPath  # noqa: E402
from nav_msgs.msg import Path as PathMessage  # noqa: E402
from rclpy.action import ActionClient  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402


def position(side: Nav2Side) -> tuple[float, float]:
    pose = side.odometry[-1].pose.pose.position
    return pose.x, pose.y


def wait_at_rest_at(side: Nav2Side, x: float, context: str = "") -> None:
    """Wait up to 5 s for the robot at rest within 0.3 m of ``x`` along the line.

    The probe's last odometry may trail an action's result under load (once, with every
    core busy, it read 15.54 m for a goal at 16 m): a robot at rest short of its goal never
    gets there, so waiting for it still tells the two apart.
    """
    side.probe.wait_for(lambda: side.speed() < 1e-3
                        and position(side)[0] == pytest.approx(x, abs=0.3), 5.0,
                        f"the robot at rest at {x:g} m (at {position(side)[0]:.2f} m when the "
                        f"result came{'; ' + context if context else ''})")


@pytest.fixture
def rig(ros_domain, ros_processes, request) -> Any:
    with nav2_side(ros_domain, ros_processes, getattr(request, "param", {})) as side:
        yield side, ros_processes


def test_a_goal_after_a_succeeded_goal_succeeds_at_its_own_goal(rig):
    side, processes = rig
    first, _ = side.send(line_path(0.0, 6.0))
    assert side.result(first, 60.0).status == GoalStatus.STATUS_SUCCEEDED
    wait_at_rest_at(side, 6.0)
    # At rest at the first goal: every odometry answered on the old path says goal_reached.
    second, feedback = side.send(line_path(0.0, 16.0))
    response = side.result(second, 60.0)
    log = processes.log("controller")
    assert response.status == GoalStatus.STATUS_SUCCEEDED, log
    assert feedback and feedback[0].feedback.distance_to_goal > 9.0
    wait_at_rest_at(side, 16.0, f"{response.result.error_msg}; {log}")


def test_a_goal_after_an_aborted_goal_ends_on_its_own_path(rig):
    side, processes = rig
    far, _ = side.send(line_path(0.0, 20.0, y=50.0, spacing=0.5))
    response = side.result(far, 30.0)
    said = (response.status, response.result.error_code, response.result.error_msg,
            processes.log("controller"))
    assert response.status == GoalStatus.STATUS_ABORTED, said
    assert response.result.error_code == FollowPath.Result.NO_VALID_CONTROL, said
    assert "50.00 m from the path" in response.result.error_msg, said
    good, _ = side.send(line_path(0.0, 8.0))
    response = side.result(good, 60.0)
    assert response.status == GoalStatus.STATUS_SUCCEEDED, (
        response.result.error_msg, processes.log("controller"))
    assert position(side)[0] == pytest.approx(8.0, abs=0.3), processes.log("controller")


def test_a_goal_after_a_cancel_ramps_up_from_the_measured_speed(rig):
    side, processes = rig
    first, _ = side.send(line_path(0.0, 60.0, spacing=0.5))
    side.probe.wait_for(lambda: side.speed() > 1.9, 30.0, "cruise speed")
    side.cancel(first)
    assert side.result(first, 10.0).status == GoalStatus.STATUS_CANCELED
    side.probe.wait_for(lambda: side.speed() < 1e-6, 10.0, "the robot stopped")
    x = position(side)[0]
    mark = len(side.ackermann)
    second, _ = side.send(line_path(x, x + 40.0, spacing=0.5))
    side.probe.wait_for(lambda: any(m.drive.speed > 1.5 for m in side.ackermann[mark:]), 30.0,
                        "the robot moving again")
    log = processes.log("controller")
    assert "continuing at 0 m/s" in log, log  # was "continuing at 2 m/s" at rest
    sent = [m for m in side.ackermann[mark:] if m.drive.speed > 0.0]
    times = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in sent])
    speeds = np.array([m.drive.speed for m in sent])
    # From rest to 1.5 m/s at the path profile's 1 m/s^2 (before: the 2 m/s^2 hard limit).
    reached = int(np.argmax(speeds > 1.5))
    assert times[reached] - times[0] > 1.2, (times[reached] - times[0], log)
    side.cancel(second)


def test_an_empty_path_without_odometry_is_an_invalid_path(ros_domain,  # noqa: F811
                                                          ros_processes):  # noqa: F811
    # No simulator: no odometry ever. The smallest odom_timeout, so a time-out would come
    # long before the worker's answer (before: CONTROLLER_TIMED_OUT, 107).
    ros_processes.start("controller", [installed_executable("controller"), *ros_args(
        PARAMS, {"odom_timeout": 0.01})], ros_environment(ros_domain))
    probe = RosProbe(ros_domain, "nav2_side")
    try:
        client = ActionClient(probe.node, FollowPath, "follow_path")
        probe.wait_for(lambda: client.wait_for_server(timeout_sec=0.1), 30.0,
                       "the follow_path action server")
        sent = probe.in_spin_thread(
            lambda: client.send_goal_async(FollowPath.Goal(path=PathMessage())))
        probe.wait_for(sent.done, 20.0, "goal acceptance")
        result = probe.in_spin_thread(sent.result().get_result_async)
        probe.wait_for(result.done, 20.0, "the FollowPath result")
        response = result.result()
        assert response.status == GoalStatus.STATUS_ABORTED
        assert response.result.error_code == FollowPath.Result.INVALID_PATH, (
            response.result.error_msg, ros_processes.log("controller"))
        assert "path is empty" in response.result.error_msg
    finally:
        probe.close()


def publish_reference_path(side: Nav2Side, path: Any) -> None:
    """A path on reference_path, latched as path_publisher sends it."""
    publisher = side.probe.node.create_publisher(PathMessage, "reference_path", QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    side.probe.wait_for(lambda: publisher.get_subscription_count() > 0, 10.0,
                        "the controller's reference_path subscription")
    publisher.publish(path)


# A loaded machine (every core busy) held the realtime simulator's odometry back more than the
# default 0.5 s odom_timeout once, and the goal ended with 107 before the topic's path came.
@pytest.mark.parametrize("rig", [{"odom_timeout": 3.0}], indirect=True)
def test_a_reference_path_message_replaces_the_goal_with_a_warning(rig):
    side, processes = rig
    goal, _ = side.send(line_path(0.0, 40.0, spacing=0.5))
    side.probe.wait_for(lambda: side.speed() > 0.5, 30.0, "the robot moving")
    x = position(side)[0]
    publish_reference_path(side, line_path(x, x + 5.0, spacing=0.5))
    response = side.result(goal, 10.0)
    assert response.status == GoalStatus.STATUS_ABORTED
    assert response.result.error_code == FollowPath.Result.UNKNOWN  # 100
    assert response.result.error_msg == "a path on reference_path replaced the goal"
    log = processes.log("controller")
    assert "[WARN]" in next(entry for entry in log.splitlines()
                            if "replaced the goal" in entry), log
    side.probe.wait_for(lambda: "new path: 11 poses" in processes.log("controller"), 10.0,
                        "the topic's path tracked")


@pytest.mark.parametrize("rig", [{"reference_path_during_goal": "ignore"}], indirect=True)
def test_with_ignore_a_reference_path_message_leaves_the_goal_running(rig):
    side, processes = rig
    # 30 m: the goal must still run when the topic's path arrives (a 10 m goal once ended
    # before a loaded machine matched the probe's publisher, and the path was then tracked).
    goal, _ = side.send(line_path(0.0, 30.0, spacing=0.5))
    side.probe.wait_for(lambda: side.speed() > 0.5, 30.0, "the robot moving")
    publish_reference_path(side, line_path(0.0, 3.0, y=2.0, spacing=0.5))
    assert position(side)[0] < 25.0, "the goal ended before the topic's path was sent"
    side.probe.wait_for(lambda: "goal holds" in processes.log("controller"), 10.0,
                        "the line saying the topic's path is ignored")
    response = side.result(goal, 60.0)
    assert response.status == GoalStatus.STATUS_SUCCEEDED, processes.log("controller")
    assert position(side) == pytest.approx((30.0, 0.0), abs=0.3)
    log = processes.log("controller")
    assert "[WARN]" in next(entry for entry in log.splitlines() if "goal holds" in entry)
    assert "new path: 7 poses" not in log
