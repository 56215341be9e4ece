# SPDX-License-Identifier: Apache-2.0
"""Drive-stack interfaces over DDS: Ackermann commands, base_link odometry, TF, FollowPath.

Real simulator and controller processes (installed executables, own ROS_DOMAIN_ID each);
the test process is the Nav2 side (an rclpy ActionClient) and the TF listener.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ros_processes import ProcessGroup, RosProbe, installed_executable, ros_environment
from ros_rig import (
    LOCKSTEP_RATE,
    PARAMS,
    Nav2Side,
    nav2_side,
    ros_args,
    start_realtime,
    straight_path,
    study_start,
)

from mpc_tracker.nodes.run_log import read_ground_truth

pytest.importorskip("ackermann_msgs.msg")
pytest.importorskip("nav2_msgs.action")
pytest.importorskip("tf2_msgs.msg")

from nav2_msgs.action import FollowPath  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402

LOCKSTEP_DURATION = 20.0  # s of simulated time


def lockstep(domain_id: int, out: Path, controller: dict, simulator: dict) -> dict:
    """A lockstep study-3 run with extra controller/simulator parameters; its ground truth."""
    env = ros_environment(domain_id)
    processes = ProcessGroup(out / "logs")
    log_file = out / "ground_truth.csv"
    try:
        processes.start("path_publisher", [installed_executable("path_publisher"), *ros_args(
            PARAMS, {"use_sim_time": True, "scenario": "study3"})], env)
        processes.start("controller", [installed_executable("controller"), *ros_args(
            PARAMS, {"use_sim_time": True, **controller})], env)
        sim = processes.start("simulator", [installed_executable("simulator"), *ros_args(PARAMS, {
            "mode": "lockstep", "rate": LOCKSTEP_RATE, "stop_after": LOCKSTEP_DURATION,
            "ground_truth_log": str(log_file), **study_start("study3"), **simulator})], env)
        assert sim.wait(timeout=240) == 0, processes.log("simulator")
    finally:
        processes.stop_all()
    return {"log": read_ground_truth(log_file), "simulator_log": processes.log("simulator"),
            "controller_log": processes.log("controller")}


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory) -> dict[str, dict]:
    from mpc_tracker.commands.ros_domain import acquire_domain_id

    lease = acquire_domain_id()
    try:
        return {
            "twist": lockstep(lease.domain_id, tmp_path_factory.mktemp("twist"), {}, {}),
            "ackermann": lockstep(lease.domain_id, tmp_path_factory.mktemp("ackermann"),
                                  {"command_type": "ackermann"}, {}),
            "base_link": lockstep(lease.domain_id, tmp_path_factory.mktemp("base_link"),
                                  {"odometry_point": "base_link"},
                                  {"odometry_point": "base_link"}),
        }
    finally:
        lease.release()


def test_ackermann_commands_drive_the_twist_loops_track(lockstep_runs):
    twist, ackermann = lockstep_runs["twist"]["log"], lockstep_runs["ackermann"]["log"]
    steps = int(LOCKSTEP_DURATION * LOCKSTEP_RATE)
    assert len(ackermann["time"]) == len(twist["time"]) == steps
    assert "stopping for this step" not in lockstep_runs["ackermann"]["simulator_log"]
    # AckermannDrive's fields are float32: the commands agree to float32's resolution, and
    # the tracks to what that rounding moves the robot (the controller is the same).
    np.testing.assert_allclose(ackermann["commands"], twist["commands"], rtol=1e-6, atol=1e-6)
    assert np.abs(ackermann["states"] - twist["states"]).max() < 1e-5


def test_base_link_odometry_gives_the_antenna_odometrys_track(lockstep_runs):
    antenna, base = lockstep_runs["twist"]["log"], lockstep_runs["base_link"]["log"]
    assert base["states"].shape == antenna["states"].shape
    assert np.abs(base["states"] - antenna["states"]).max() <= 1e-6
    assert "stopping for this step" not in lockstep_runs["base_link"]["simulator_log"]


# -- realtime: FollowPath, TF -----------------------------------------------------------------
@pytest.fixture
def nav2(ros_domain, ros_processes) -> Any:
    with nav2_side(ros_domain, ros_processes) as side:
        yield side, ros_processes


def test_follow_path_goal_gets_feedback_and_succeeds_at_the_goal(nav2):
    side, processes = nav2
    handle, feedback = side.send(straight_path(8.0))
    response = side.result(handle, 60.0)
    assert response.status == 4, processes.log("controller")  # GoalStatus.STATUS_SUCCEEDED
    assert response.result.error_code == FollowPath.Result.NONE
    assert len(feedback) > 10
    distances = [f.feedback.distance_to_goal for f in feedback]
    assert distances[0] > 6.0 and min(distances) < 1.0
    assert max(f.feedback.speed for f in feedback) > 1.0
    final = side.odometry[-1].pose.pose.position
    assert final.x == pytest.approx(8.0, abs=0.3)


def test_cancel_stops_the_robot_with_steering_held(nav2):
    side, processes = nav2
    handle, _ = side.send(straight_path(40.0))
    side.probe.wait_for(lambda: side.speed() > 1.0, 20.0, "the robot moving")
    before = len(side.ackermann)
    side.cancel(handle)
    response = side.result(handle, 10.0)
    assert response.status == 5, processes.log("controller")  # GoalStatus.STATUS_CANCELED
    side.probe.wait_for(lambda: side.speed() < 1e-6, 10.0, "the robot stopped")
    # Commands already on their way when the cancel was sent still move; from the first stop on
    # every command is a stop with the steering the last moving command had.
    sent = list(side.ackermann)
    first_stop = next(i for i in range(before, len(sent)) if sent[i].drive.speed == 0.0)
    held = sent[first_stop - 1].drive.steering_angle
    stops = sent[first_stop:]
    assert stops and all(msg.drive.speed == 0.0 for msg in stops)
    assert all(msg.drive.steering_angle == held for msg in stops)
    assert all(msg.header.frame_id == "base_link" for msg in stops)


def test_a_new_goal_mid_drive_continues_without_slowing_down(nav2):
    side, processes = nav2
    first, _ = side.send(straight_path(30.0))
    side.probe.wait_for(lambda: side.speed() > 1.9, 30.0, "cruise speed")
    cruise = side.speed()
    mark = len(side.odometry)
    second, _ = side.send(straight_path(40.0))  # Nav2's replan: the plan again, longer
    preempted = side.result(first, 10.0)
    assert preempted.status == 6  # GoalStatus.STATUS_ABORTED, as Nav2 ends a preempted goal
    assert preempted.result.error_code == FollowPath.Result.NONE
    assert "preempted" in preempted.result.error_msg
    time.sleep(2.0)
    speeds = [math.hypot(m.twist.twist.linear.x, m.twist.twist.linear.y)
              for m in side.odometry[mark:]]
    assert min(speeds) > 0.95 * cruise, processes.log("controller")
    side.cancel(second)


def test_tf_and_tf_static_are_published_and_a_wrong_child_frame_aborts_the_goal(
        ros_domain, ros_processes):
    start_realtime(ros_processes, ros_environment(ros_domain),
                   controller={"odometry_point": "base_link"})
    probe = RosProbe(ros_domain, "tf_listener")
    try:
        tf = probe.collect(TFMessage, "/tf", QoSProfile(
            depth=100, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE))
        static = probe.collect(TFMessage, "/tf_static", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        probe.wait_for(lambda: len(tf) > 5 and static, 20.0, "/tf and /tf_static")
        (offset,) = static[0].transforms
        assert (offset.header.frame_id, offset.child_frame_id) == ("base_link", "gps_link")
        assert (offset.transform.translation.x, offset.transform.translation.y) == \
            pytest.approx((1.25, 0.0))
        (pose,) = tf[-1].transforms
        assert (pose.header.frame_id, pose.child_frame_id) == ("map", "base_link")
        assert pose.transform.translation.x == pytest.approx(-1.25)  # antenna at the origin
        # The simulator's odometry is the antenna's: a base_link controller refuses it.
        side = Nav2Side(probe, ros_processes)
        handle, _ = side.send(straight_path(10.0))
        response = side.result(handle, 20.0)
        assert response.status == 6
        assert response.result.error_code == FollowPath.Result.TF_ERROR
        assert "child_frame_id 'gps_link' is not 'base_link'" in response.result.error_msg
    finally:
        probe.close()
