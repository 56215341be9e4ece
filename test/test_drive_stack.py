# SPDX-License-Identifier: Apache-2.0
"""Drive-stack conversions and decisions without ROS: base_link odometry, Ackermann rates,
child frame refusals, halts and FollowPath goal outcomes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_tracker.control.control_loop import SUCCEEDED, ControlLoop, Fix, planned_rates
from mpc_tracker.control.model import VehicleGeometry, dynamics
from mpc_tracker.control.vehicle_frame import antenna_of_base, antenna_twist, base_of_antenna
from mpc_tracker.messages import MessageBuilder, ackermann_input, rclpy_types
from mpc_tracker.params import resolve

GEOMETRY = VehicleGeometry(2.5, 1.25, 0.4)


@pytest.mark.parametrize("phi", [0.0, 0.7, -2.5])
@pytest.mark.parametrize("motion", [(1.5, 0.3), (0.8, -0.4), (2.0, 0.0)])
def test_antenna_twist_of_a_rear_axle_twist_is_the_models(phi, motion):
    speed, steering = motion
    yaw_rate = speed * math.tan(steering) / GEOMETRY.wheelbase
    base = np.array([3.0, -2.0, phi])
    antenna, twist = antenna_of_base(base, (speed, 0.0, yaw_rate), GEOMETRY)
    a, b = GEOMETRY.gps_offset_forward, GEOMETRY.gps_offset_left
    assert twist == pytest.approx((speed - b * yaw_rate, a * yaw_rate, yaw_rate))
    assert twist == pytest.approx(antenna_twist(np.array(motion), GEOMETRY))
    # The same velocity in the map frame as the model's antenna dynamics.
    rotation = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    world = rotation @ np.array(twist[:2])
    model = dynamics(antenna, np.array(motion), GEOMETRY)
    np.testing.assert_allclose(world, model[:2], atol=1e-12)
    assert antenna[:2] == pytest.approx(base[:2] + rotation @ np.array([a, b]))
    back, back_twist = base_of_antenna(antenna, twist, GEOMETRY)
    np.testing.assert_allclose(back, base, atol=1e-12)
    assert back_twist == pytest.approx((speed, 0.0, yaw_rate), abs=1e-12)


def test_ackermann_message_carries_the_command_and_rate_magnitudes():
    builder = MessageBuilder(rclpy_types)
    msg = builder.ackermann(5, "base_link", np.array([1.5, -0.2]), (-0.3, 0.5, -2.0))
    assert msg.header.frame_id == "base_link"
    assert (msg.drive.speed, msg.drive.steering_angle) == pytest.approx((1.5, -0.2))
    assert (msg.drive.steering_angle_velocity, msg.drive.acceleration, msg.drive.jerk) == \
        pytest.approx((0.3, 0.5, 2.0))
    np.testing.assert_allclose(ackermann_input(msg.drive), [1.5, -0.2], rtol=1e-7)


def test_planned_rates_are_the_plans_first_differences():
    inputs = np.array([[1.0, 0.1], [1.2, 0.15], [1.3, 0.2]])
    steering, acceleration, jerk = planned_rates(inputs, 0.1)
    assert steering == pytest.approx(0.5)
    assert acceleration == pytest.approx(2.0)
    assert jerk == pytest.approx(10.0)  # |1.3 - 2.4 + 1.0| / 0.01
    assert planned_rates(inputs[:1], 0.1) == (0.0, 0.0, 0.0)


def straight_loop(**overrides) -> ControlLoop:
    loop = ControlLoop(resolve({"path_speed": 1.0, **overrides}))
    poses = np.column_stack([np.linspace(0.0, 20.0, 41), np.zeros(41), np.zeros(41)])
    assert loop.receive_path(poses, None, "map").accepted
    return loop


def fix(time: float, child: str, state, twist=(0.0, 0.0, 0.0)) -> Fix:
    return Fix(int(round(time * 1e9)), "map", child, np.asarray(state, dtype=float), twist)


def test_child_frame_mismatch_is_refused_with_a_stop_and_the_reason():
    loop = straight_loop()
    decision = loop.receive_odometry(fix(0.0, "base_link", [0.0, 0.0, 0.0]), 0.0)
    assert decision.stopped and decision.command[0] == 0.0
    assert decision.reason == "child_frame"
    assert "'base_link' is not 'gps_link'" in decision.message
    assert loop.goal_report(decision).outcome == "TF_ERROR"
    loop = straight_loop(odometry_point="base_link")
    decision = loop.receive_odometry(fix(0.0, "gps_link", [0.0, 0.0, 0.0]), 0.0)
    assert decision.reason == "child_frame" and "'gps_link' is not 'base_link'" in decision.message


def test_base_link_odometry_drives_as_the_antennas():
    antenna, base = straight_loop(), straight_loop(odometry_point="base_link")
    state = np.array([0.3, 0.2, 0.05])
    twist = antenna_twist(np.array([0.5, 0.1]), antenna.settings.geometry)
    for k in range(5):
        base_state, base_twist = base_of_antenna(state, twist, antenna.settings.geometry)
        a = antenna.receive_odometry(fix(0.1 * k, "gps_link", state, twist), 0.1 * k)
        b = base.receive_odometry(fix(0.1 * k, "base_link", base_state, base_twist), 0.1 * k)
        assert a.step is not None and b.step is not None
        np.testing.assert_allclose(a.command, b.command, atol=1e-9)
        state = state + np.array([0.05, 0.0, 0.0])


def test_a_halt_stops_until_a_new_path():
    loop = straight_loop()
    assert loop.receive_odometry(fix(0.0, "gps_link", [0.0, 0.0, 0.0]), 0.0).step is not None
    halted = loop.halt("FollowPath goal canceled")
    assert halted.command[0] == 0.0
    later = loop.receive_odometry(fix(0.1, "gps_link", [0.0, 0.0, 0.0]), 0.1)
    assert later.stopped and "canceled" in later.message
    poses = np.column_stack([np.linspace(0.0, 10.0, 21), np.zeros(21), np.zeros(21)])
    assert loop.receive_path(poses, None, "map").accepted
    assert loop.receive_odometry(fix(0.2, "gps_link", [0.0, 0.0, 0.0]), 0.2).step is not None


def test_goal_reports_distance_and_success_at_the_goal():
    loop = straight_loop()
    first = loop.receive_odometry(fix(0.0, "gps_link", [0.0, 0.0, 0.0]), 0.0)
    report = loop.goal_report(first)
    assert report.outcome == "" and report.distance_to_goal == pytest.approx(20.0, abs=0.2)
    at_goal = loop.receive_odometry(fix(1.0, "gps_link", [20.0, 0.0, 0.0]), 1.0)
    assert loop.goal_report(at_goal).outcome == SUCCEEDED


def test_goal_too_far_from_the_path_is_aborted():
    loop = straight_loop(max_path_distance=1.0)
    decision = loop.receive_odometry(fix(0.0, "gps_link", [5.0, 4.0, 0.0]), 0.0)
    report = loop.goal_report(decision)
    assert report.outcome == "NO_VALID_CONTROL" and "from the path" in report.message


def test_silence_during_a_goal_times_out():
    loop = straight_loop()
    assert not loop.odometry_silent(10.2, since=10.0)
    assert loop.odometry_silent(10.6, since=10.0)
    assert loop.goal_report(loop.silence_stop()).outcome == "CONTROLLER_TIMED_OUT"
