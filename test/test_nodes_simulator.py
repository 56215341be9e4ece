# SPDX-License-Identifier: Apache-2.0
"""The installed simulator as its own process, driven by this test's node over real DDS."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_path
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from ros_processes import installed_executable
from rosgraph_msgs.msg import Clock

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.vehicle_frame import antenna_motion
from mpc_tracker.messages import pose_state, stamp_nanoseconds, stamp_seconds
from mpc_tracker.nodes.qos import ROS_MESSAGES, qos_profile
from mpc_tracker.nodes.run_log import read_ground_truth
from mpc_tracker.topics import CLOCK, COMMAND_VELOCITY, GROUND_TRUTH, ODOMETRY

TIMEOUT = 20.0
GEOMETRY = VehicleGeometry()


def odometry_state(msg: Odometry) -> np.ndarray:
    return pose_state(msg.pose.pose)


def odometry_motion(msg: Odometry) -> np.ndarray:
    twist = msg.twist.twist
    return antenna_motion(twist.linear.x, twist.angular.z, GEOMETRY)


def start_simulator(processes, env, **overrides):
    params = get_package_share_path("mpc_tracker") / "config" / "params.yaml"
    args = []
    for name, value in overrides.items():
        args += ["-p", f"{name}:={value}"]
    return processes.start("simulator", [installed_executable("simulator"), "--ros-args",
                                         "--params-file", params, *args], env)


def test_realtime_drives_the_commanded_arc_and_stops_when_commands_go_stale(
    ros_probe, ros_processes, ros_local_env
):
    process = start_simulator(ros_processes, ros_local_env, mode="realtime",
                              command_timeout=0.3)
    node = ros_probe.node
    truth = ros_probe.collect(Odometry, f"/simulator/{GROUND_TRUTH.name[2:]}",
                              qos_profile(GROUND_TRUTH.qos))
    odometry = ros_probe.collect(Odometry, ODOMETRY.name, qos_profile(ODOMETRY.qos))
    commands = node.create_publisher(TwistStamped, COMMAND_VELOCITY.name,
                                     qos_profile(COMMAND_VELOCITY.qos))
    ros_probe.wait_for(lambda: len(truth) > 10, TIMEOUT, "ground truth")
    assert odometry_state(truth[-1]).tolist() == [0.0, 0.0, 0.0]  # no command: standing

    steering = 0.2
    command = np.array([1.0, steering])

    def send():
        commands.publish(ROS_MESSAGES.command(node.get_clock().now().nanoseconds, "gps_link",
                                              command, GEOMETRY.wheelbase))

    timer = node.create_timer(0.05, send)
    moving = ros_probe.wait_for(lambda: [m for m in list(odometry)
                                         if m.twist.twist.linear.x > 0.5], TIMEOUT, "motion")
    # The odometry's twist gives back the commanded speed and steering angle.
    np.testing.assert_allclose(odometry_motion(moving[-1]), command, atol=1e-9)
    ros_probe.wait_for(lambda: math.hypot(*odometry_state(truth[-1])[:2]) > 1.0, TIMEOUT,
                       "the vehicle to drive 1 m")
    state = odometry_state(truth[-1])
    assert state[2] > 0.0  # a left turn: alpha = atan(w L / v) > 0

    timer.cancel()  # commands go stale: the vehicle stops (speed 0, steering held)
    stopped = ros_probe.wait_for(
        lambda: [m for m in list(truth)[-5:] if m.twist.twist.linear.x == 0.0], TIMEOUT,
        "the vehicle to stop")
    assert odometry_motion(stopped[-1])[0] == 0.0
    resting, count = odometry_state(truth[-1]), len(truth)
    ros_probe.wait_for(lambda: len(truth) > count + 10, TIMEOUT, "more steps")
    np.testing.assert_array_equal(odometry_state(truth[-1]), resting)
    assert process.poll() is None


def test_lockstep_waits_for_the_command_of_each_step_and_times_out_to_a_stop(
    ros_probe, ros_processes, ros_local_env
):
    start_simulator(ros_processes, ros_local_env, mode="lockstep", rate=10.0,
                    lockstep_timeout=2.0, lockstep_start_timeout=1.0, initial_speed=1.0)
    node = ros_probe.node
    clock = ros_probe.collect(Clock, CLOCK.name, qos_profile(CLOCK.qos))
    odometry = ros_probe.collect(Odometry, ODOMETRY.name, qos_profile(ODOMETRY.qos))
    commands = node.create_publisher(TwistStamped, COMMAND_VELOCITY.name,
                                     qos_profile(COMMAND_VELOCITY.qos))
    # Step 0 is re-sent until its command comes; here none comes: after the start timeout
    # (the first command's) the step is taken with a stop and simulated time moves on.
    ros_probe.wait_for(lambda: any(stamp_seconds(c.clock) > 0.0 for c in list(clock)),
                       TIMEOUT, "a timed-out step")
    assert "no command for t = 0.000 s within 1 s: stopping" in ros_processes.log("simulator")
    # A command for the current step advances it at once, one period.
    # The step after the timed-out one (a late re-send of step 0 may still arrive after it).
    current = ros_probe.wait_for(
        lambda: [m for m in list(odometry) if stamp_seconds(m.header.stamp) > 0.0][-1:],
        TIMEOUT, "odometry of the next step")[0]
    seen = stamp_seconds(current.header.stamp)
    commands.publish(ROS_MESSAGES.command(stamp_nanoseconds(current.header.stamp), "gps_link",
                                          np.array([1.0, 0.0]), GEOMETRY.wheelbase))
    after = ros_probe.wait_for(
        lambda: [m for m in list(odometry) if stamp_seconds(m.header.stamp) > seen + 1e-9],
        TIMEOUT, "the next step")
    assert stamp_seconds(after[0].header.stamp) == pytest.approx(seen + 0.1, abs=1e-9)
    assert after[0].twist.twist.linear.x == 1.0


def test_runtime_parameter_changes_are_refused_not_silently_ignored(
    ros_probe, ros_processes, ros_local_env
):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    process = start_simulator(ros_processes, ros_local_env, mode="realtime")
    request = SetParameters.Request(parameters=[Parameter(
        name="wheelbase",
        value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=3.0))])
    result = ros_probe.call(SetParameters, "/simulator/set_parameters", request,
                            timeout=TIMEOUT).results[0]
    assert not result.successful
    assert "read-only" in result.reason
    assert process.poll() is None


@pytest.mark.parametrize("ending", ["stop_after", "sigint"])
def test_realtime_logs_every_published_step_once_also_the_last(
    ros_probe, ros_processes, ros_local_env, tmp_path, ending
):
    """A period is integrated at the next tick; the last one when the node ends."""
    log_path = tmp_path / "truth.csv"
    odometry = ros_probe.collect(Odometry, ODOMETRY.name, qos_profile(ODOMETRY.qos))
    overrides = {"mode": "realtime", "rate": 20.0, "ground_truth_log": str(log_path),
                 "initial_speed": 1.0}
    if ending == "stop_after":
        overrides["stop_after"] = 4.0
    process = start_simulator(ros_processes, ros_local_env, **overrides)
    ros_probe.wait_for(lambda: len(odometry) >= 5, TIMEOUT, "odometry")
    if ending == "sigint":
        ros_processes.interrupt("simulator")
    assert process.wait(timeout=TIMEOUT) == 0, ros_processes.log("simulator")
    log = read_ground_truth(log_path)
    steps = len(log["time"])
    if ending == "stop_after":
        assert steps == 80  # 4 s at 20 Hz, each step logged once
    assert steps >= 5 and np.all(np.diff(log["time"]) > 0.0)
    # Each published step is logged, the last one too (the probe may miss the first ones).
    published = np.array(sorted(stamp_seconds(m.header.stamp) for m in list(odometry)))
    gaps = np.abs(published[:, None] - log["time"][None, :]).min(axis=1)
    assert gaps.max() < 1e-6
    # The last step is logged too: the probe's last, or the one whose odometry was still in
    # flight (best effort) when the node stopped.
    assert -1e-6 < log["time"][-1] - published[-1] < 1.5 / overrides["rate"]


@pytest.mark.parametrize(("sent", "applied", "warning"), [
    ([-2.0, 0.1], [-1.0, 0.1], "backwards beyond reverse_speed_limit 1 m/s"),
    ([1e6, 0.1], [2.0, 0.1], "above speed_limit"),
    ([1.0, math.radians(89.0)], [1.0, math.radians(30.0)], "beyond steering_limit"),
])
def test_commands_beyond_the_vehicle_are_clamped_with_a_warning(
    ros_probe, ros_processes, ros_local_env, sent, applied, warning
):
    """A real drive saturates or refuses such commands; the simulator must not apply them."""
    start_simulator(ros_processes, ros_local_env, mode="realtime", command_timeout=0.3)
    node = ros_probe.node
    truth = ros_probe.collect(Odometry, f"/simulator/{GROUND_TRUTH.name[2:]}",
                              qos_profile(GROUND_TRUTH.qos))
    commands = node.create_publisher(TwistStamped, COMMAND_VELOCITY.name,
                                     qos_profile(COMMAND_VELOCITY.qos))
    msg = TwistStamped()
    msg.header.frame_id = "base_link"
    msg.twist.linear.x = sent[0]
    msg.twist.angular.z = sent[0] * math.tan(sent[1]) / GEOMETRY.wheelbase

    def send():
        msg.header.stamp = node.get_clock().now().to_msg()
        commands.publish(msg)

    timer = node.create_timer(0.05, send)
    ros_probe.wait_for(lambda: warning in ros_processes.log("simulator"), TIMEOUT,
                       f"the simulator's warning '{warning}'")
    ros_probe.wait_for(lambda: len(truth) > 20, TIMEOUT, "steps")
    timer.cancel()
    motion = odometry_motion(list(truth)[-1])
    if applied[0] != 0.0:
        np.testing.assert_allclose(motion, applied, atol=1e-9)
    else:  # standing: the twist carries no steering; the vehicle did not move back
        assert motion[0] == 0.0
        assert odometry_state(list(truth)[-1])[0] >= 0.0


def test_a_commonroad_single_track_plant_drives_behind_the_node(
    ros_probe, ros_processes, ros_local_env
):
    """plant_model st, vehicle 2: the node integrates CommonRoad's model, not ours."""
    from mpc_tracker.sim.plants import vehicle_wheelbase

    wheelbase = vehicle_wheelbase(2)
    start_simulator(ros_processes, ros_local_env, mode="realtime", plant_model="st",
                    vehicle=2, wheelbase=wheelbase, speed_limit=10.0, command_timeout=0.5)
    node = ros_probe.node
    truth = ros_probe.collect(Odometry, f"/simulator/{GROUND_TRUTH.name[2:]}",
                              qos_profile(GROUND_TRUTH.qos))
    commands = node.create_publisher(TwistStamped, COMMAND_VELOCITY.name,
                                     qos_profile(COMMAND_VELOCITY.qos))
    command = np.array([3.0, 0.1])

    def send():
        commands.publish(ROS_MESSAGES.command(node.get_clock().now().nanoseconds, "base_link",
                                              command, wheelbase))

    timer = node.create_timer(0.05, send)
    ros_probe.wait_for(lambda: truth and truth[-1].twist.twist.linear.x > 0.5, TIMEOUT,
                       "the ST plant to move")
    ros_probe.wait_for(lambda: math.hypot(*odometry_state(truth[-1])[:2]) > 2.0, TIMEOUT,
                       "the ST plant to drive 2 m")
    timer.cancel()
    assert odometry_state(truth[-1])[2] > 0.0  # turning left


def test_a_wheelbase_that_is_not_the_vehicle_s_is_refused_at_start(
    ros_processes, ros_local_env
):
    process = start_simulator(ros_processes, ros_local_env, plant_model="st", vehicle=2)
    assert process.wait(timeout=30) == 2
    log = ros_processes.log("simulator")
    assert "is not vehicle 2's" in log and "Traceback" not in log
