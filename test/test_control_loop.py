# SPDX-License-Identifier: Apache-2.0
"""The control loop's decisions, without ROS: what each odometry and path gets.

The controller node and replay-check drive this class; their own tests check the wiring.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from loop_helpers import STEP, circle_poses, on_path_fix, started_loop

from mpc_tracker.control.control_loop import START_SPEED, ControlLoop, Fix
from mpc_tracker.params import resolve


@pytest.fixture
def values() -> dict:
    return resolve({})


def test_no_command_is_sent_before_a_path_arrives(values):
    loop = ControlLoop(values)
    decision = loop.receive_odometry(on_path_fix(loop, 0.0), 0.0)
    assert decision.command is None
    assert "waiting for reference_path" in decision.message


def test_good_odometry_on_a_path_gets_a_tracking_step(values):
    loop = started_loop(values)
    decision = loop.receive_odometry(on_path_fix(loop, 0.0), 0.0)
    assert decision.step is not None and decision.level == "ok"
    assert decision.values["status"] == "solved"
    for k in range(1, 20):
        decision = loop.receive_odometry(on_path_fix(loop, k * STEP), k * STEP)
    assert decision.command[0] > 0.0  # ramping up along the path


@pytest.mark.parametrize(("change", "reason", "level"), [
    ({"state": np.array([math.nan, 0.0, 0.0])}, "nonfinite", "warn"),
    ({"twist": (math.inf, 0.0, 0.0)}, "nonfinite", "warn"),
    ({"frame": "odom"}, "frame", "error"),
])
def test_bad_odometry_gets_a_stop_with_the_steering_held(values, change, reason, level):
    loop = started_loop(values)
    for k in range(15):
        decision = loop.receive_odometry(on_path_fix(loop, k * STEP), k * STEP)
    moving = decision.command.copy()
    assert moving[0] > 0.0
    fix = on_path_fix(loop, 1.5, frame=change.get("frame", "map"))
    if "state" in change or "twist" in change:
        fix = Fix(fix.stamp_ns, fix.frame_id, fix.child_frame_id,
                  change.get("state", fix.state), change.get("twist", fix.twist))
    stop = loop.receive_odometry(fix, 1.5)
    assert stop.reason == reason and stop.level == level and stop.step is None
    np.testing.assert_array_equal(stop.command, [0.0, moving[1]])
    # The rate limits restart from the stop: the next step accelerates from 0.
    after = loop.receive_odometry(on_path_fix(loop, 1.6), 1.6)
    assert after.step is not None
    assert after.command[0] <= values["acceleration_limit"] * STEP + 1e-9


def test_odometry_older_than_the_timeout_gets_a_stop(values):
    loop = started_loop(values)
    fix = on_path_fix(loop, 0.0)
    decision = loop.receive_odometry(fix, values["odom_timeout"] + 0.01)
    assert decision.reason == "stale" and decision.command[0] == 0.0


def test_odometry_one_tolerance_ahead_of_the_clock_is_taken_and_beyond_it_refused(values):
    """A sim clock one lockstep step (0.1 s) behind the odometry, late in a run: taken."""
    loop = started_loop(values)
    tolerance = values["odom_future_tolerance"]
    for now in (1.0, 49.5, 1234.5):
        taken = loop.receive_odometry(on_path_fix(loop, now + tolerance), now)
        assert taken.reason != "future", taken.message
        refused = loop.receive_odometry(on_path_fix(loop, now + tolerance + 1e-3), now)
        assert refused.reason == "future" and refused.command[0] == 0.0


def test_a_refused_path_stops_the_robot_and_a_good_path_resumes(values):
    loop = started_loop(values)
    outcome = loop.receive_path(np.zeros((1, 3)), None, "map")
    assert not outcome.accepted and "refused" in outcome.message
    decision = loop.receive_odometry(on_path_fix(loop, 0.0), 0.0)
    assert decision.reason == "path" and decision.command[0] == 0.0
    assert loop.receive_path(circle_poses(), None, "map").accepted
    assert loop.receive_odometry(on_path_fix(loop, 0.1), 0.1).step is not None


def test_repeated_odometry_gets_the_same_answer_without_a_new_step(values):
    loop = started_loop(values)
    for k in range(10):
        first = loop.receive_odometry(on_path_fix(loop, k * STEP), k * STEP)
    again = loop.receive_odometry(on_path_fix(loop, 0.9), 0.95)
    assert again.repeated and again.step is None
    np.testing.assert_array_equal(again.command, first.command)


def test_a_frozen_sensor_repeating_an_old_fix_gets_a_stop(values):
    loop = started_loop(values)
    for k in range(10):
        loop.receive_odometry(on_path_fix(loop, k * STEP), k * STEP)
    frozen = loop.receive_odometry(on_path_fix(loop, 0.9), 0.9 + values["odom_timeout"] + 0.1)
    assert not frozen.repeated and frozen.reason == "stale" and frozen.command[0] == 0.0


@pytest.mark.parametrize(("speed", "expected_steering"), [
    (0.03, 0.0),  # below START_SPEED: the twist's yaw rate is noise
    (0.5, 0.3),
])
def test_the_rate_limits_start_from_the_measured_motion(values, speed, expected_steering):
    assert (speed < START_SPEED) == (expected_steering == 0.0)
    loop = started_loop(values)
    decision = loop.receive_odometry(on_path_fix(loop, 0.0, speed=speed, steering=0.3), 0.0)
    largest_change = values["steering_rate_limit"] * values["step_time"] + 1e-6
    assert abs(decision.command[1] - expected_steering) <= largest_change


def test_a_given_initial_command_is_where_the_rate_limits_start(values):
    loop = ControlLoop(values, initial_command=np.array([0.4, -0.2]))
    loop.receive_path(circle_poses(), None, "map")
    decision = loop.receive_odometry(on_path_fix(loop, 0.0, speed=1.0, steering=0.3), 0.0)
    rate = values["steering_rate_limit"]
    assert abs(decision.command[1] - (-0.2)) <= rate * values["step_time"] + 1e-6


def test_the_watchdog_stops_a_moving_robot_after_the_timeout_only(values):
    loop = started_loop(values)
    for k in range(15):
        loop.receive_odometry(on_path_fix(loop, k * STEP), k * STEP)
    last = 14 * STEP
    assert loop.watchdog(last + values["odom_timeout"] - 0.01) is None
    stop = loop.watchdog(last + values["odom_timeout"] + 0.01)
    assert stop is not None and stop.reason == "silence" and stop.command[0] == 0.0
    assert loop.watchdog(last + 10.0) is None  # stopped already: nothing more to stop


def test_unreadable_odometry_stops_and_forgets_the_last_answer(values):
    loop = started_loop(values)
    fix = on_path_fix(loop, 0.0)
    loop.receive_odometry(fix, 0.0)
    stop = loop.unreadable("truncated")
    assert stop.level == "error" and "truncated" in stop.message and stop.command[0] == 0.0
    assert not loop.receive_odometry(fix, 0.0).repeated


def test_a_parameter_change_continues_from_the_last_command(values):
    loop = started_loop(values)
    for k in range(15):
        before = loop.receive_odometry(on_path_fix(loop, k * STEP), k * STEP)
    loop.set_parameters({**values, "horizon_steps": 20})
    assert loop.settings.horizon_steps == 20
    after = loop.receive_odometry(on_path_fix(loop, 1.5), 1.5)
    assert after.step is not None
    assert abs(after.command[0] - before.command[0]) <= (
        values["acceleration_limit"] * STEP + 1e-6)


def test_refusal_messages_print_a_few_digits_and_name_what_is_wrong(values):
    loop = started_loop(values)
    fix = on_path_fix(loop, 0.0)
    huge = Fix(fix.stamp_ns, "map", "gps_link", np.array([1e300, math.nan, 0.0]), fix.twist)
    message = loop.receive_odometry(huge, 0.0).message
    assert "pose" in message and "1e+300" in message and len(message) < 100
    bad_twist = Fix(fix.stamp_ns + 1, "map", "gps_link", fix.state, (math.nan, 0.0, 0.0))
    assert "twist" in loop.receive_odometry(bad_twist, 0.0).message


def test_a_parameter_change_while_driving_does_not_ramp_up_from_rest_again(values):
    loop = started_loop(values)
    for k in range(40):
        before = loop.receive_odometry(on_path_fix(loop, k * STEP, speed=loop.command[0]),
                                       k * STEP)
    assert before.command[0] > 1.0
    loop.set_parameters({**values, "horizon_steps": 15})
    after = loop.receive_odometry(on_path_fix(loop, 4.0, speed=before.command[0]), 4.0)
    # The reference goes on at the robot's speed: the plan's first speed stays near cruise.
    assert after.step.reference.inputs[0, 0] > 0.9 * before.command[0]


def test_a_pause_stops_keeps_the_path_and_the_next_odometry_drives_on_from_rest(values):
    """A deactivated managed controller: one stop, then (reactivated) tracking from rest."""
    loop = started_loop(values)
    for k in range(30):
        loop.receive_odometry(on_path_fix(loop, k * STEP, speed=loop.command[0]), k * STEP)
    assert loop.command[0] > 0.5
    steering = loop.command[1]
    stop = loop.pause("controller deactivated")
    assert stop.command[0] == 0.0 and stop.command[1] == steering
    assert stop.message == "stopped: controller deactivated" and stop.level == "warn"
    resumed = loop.receive_odometry(on_path_fix(loop, 10.0), 10.0)
    assert resumed.step is not None and resumed.level == "ok"  # the path is kept
    assert 0.0 < resumed.command[0] <= values["acceleration_limit"] * STEP + 1e-6
