# SPDX-License-Identifier: Apache-2.0
"""FollowPath goals in the control loop, without ROS: each goal's outcome from its own path.

The controller node builds a goal's path off the control thread; odometry arriving before
it is swapped in is still answered on the previous path. Before, what the loop decided there
became the new goal's outcome: after a goal that succeeded, the next one came back SUCCEEDED
"goal reached" while the robot drove on; after a goal 50 m from its path, the next good goal
came back ABORTED "robot is 50.00 m from the path"; with no odometry at all, an empty path's
goal timed out (107) before its path was refused (103). A replan after a cancel continued
from the speed before the cancel, not the measured one.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_tracker.control.control_loop import SUCCEEDED, ControlLoop, Fix
from mpc_tracker.control.model import rk4_step
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import resolve


def line(start: float, end: float, y: float = 0.0, spacing: float = 0.5) -> np.ndarray:
    x = np.arange(start, end + 1e-9, spacing)
    return np.column_stack([x, np.full_like(x, y), np.full_like(x, math.nan)])


def fix(time: float, state, speed: float = 0.0, loop: ControlLoop | None = None) -> Fix:
    twist = (speed, 0.0, 0.0)
    if loop is not None:
        twist = antenna_twist(np.array([speed, 0.0]), loop.settings.geometry)
    return Fix(int(round(time * 1e9)), "map", "gps_link", np.asarray(state, dtype=float), twist)


def at_the_end_of_a_goal() -> ControlLoop:
    loop = ControlLoop(resolve({"path_speed": 1.0}))
    loop.goal_started()
    assert loop.receive_path(line(0.0, 20.0), None, "map", goal=True).accepted
    done = loop.receive_odometry(fix(0.0, [20.0, 0.0, 0.0]), 0.0)
    assert loop.goal_report(done).outcome == SUCCEEDED
    return loop


def test_a_new_goal_does_not_end_with_the_previous_goals_success():
    loop = at_the_end_of_a_goal()
    loop.goal_started()  # a 30 m goal: its path is being built
    old = loop.receive_odometry(fix(0.1, [20.0, 0.0, 0.0]), 0.1)
    assert old.step.status == "goal_reached"  # still the old path's answer: a stop
    report = loop.goal_report(old)
    assert report.outcome == "" and math.isnan(report.distance_to_goal)
    assert loop.receive_path(line(20.0, 50.0), None, "map", goal=True).accepted
    new = loop.receive_odometry(fix(0.2, [20.0, 0.0, 0.0]), 0.2)
    report = loop.goal_report(new)
    assert report.outcome == "" and report.distance_to_goal == pytest.approx(30.0, abs=0.3)
    assert new.command[0] > 0.0


def test_a_new_goal_does_not_end_with_the_previous_goals_refusal():
    loop = ControlLoop(resolve({"max_path_distance": 10.0}))
    loop.goal_started()
    assert loop.receive_path(line(0.0, 20.0, y=50.0), None, "map", goal=True).accepted
    far = loop.receive_odometry(fix(0.0, [0.0, 0.0, 0.0]), 0.0)
    report = loop.goal_report(far)
    assert report.outcome == "NO_VALID_CONTROL" and "50.00 m from the path" in report.message
    loop.goal_started()
    still_far = loop.receive_odometry(fix(0.1, [0.0, 0.0, 0.0]), 0.1)
    assert "50.00 m" in still_far.message
    assert loop.goal_report(still_far).outcome == ""
    assert loop.receive_path(line(0.0, 20.0), None, "map", goal=True).accepted
    good = loop.receive_odometry(fix(0.2, [0.0, 0.0, 0.0]), 0.2)
    assert loop.goal_report(good).outcome == "" and good.command[0] > 0.0


def test_a_new_goal_does_not_end_with_the_refused_path_of_the_one_before():
    loop = ControlLoop(resolve())
    loop.goal_started()
    assert not loop.receive_path(np.zeros((0, 3)), None, "map", goal=True).accepted
    refused = loop.receive_odometry(fix(0.0, [0.0, 0.0, 0.0]), 0.0)
    assert loop.goal_report(refused).outcome == "INVALID_PATH"
    loop.goal_started()
    waiting = loop.receive_odometry(fix(0.1, [0.0, 0.0, 0.0]), 0.1)
    assert waiting.reason == "path" and loop.goal_report(waiting).outcome == ""
    assert loop.receive_path(line(0.0, 20.0), None, "map", goal=True).accepted
    good = loop.receive_odometry(fix(0.2, [0.0, 0.0, 0.0]), 0.2)
    assert good.step is not None and loop.goal_report(good).outcome == ""


def test_silence_before_the_goals_path_is_judged_is_no_timeout():
    loop = ControlLoop(resolve())  # no odometry has ever come
    loop.goal_started()
    assert loop.odometry_silent(10.6, since=10.0)
    assert loop.goal_report(loop.silence_stop()).outcome == ""  # was CONTROLLER_TIMED_OUT
    outcome = loop.receive_path(np.zeros((0, 3)), None, "map", goal=True)
    assert not outcome.accepted and "path is empty" in outcome.message  # INVALID_PATH
    # A good goal path with no odometry still times out, once it is the tracked one.
    loop.goal_started()
    assert loop.receive_path(line(0.0, 20.0), None, "map", goal=True).accepted
    assert loop.goal_report(loop.silence_stop()).outcome == "CONTROLLER_TIMED_OUT"


def test_a_goal_resending_the_canceled_goals_path_drives_again():
    loop = ControlLoop(resolve())
    loop.goal_started()
    assert loop.receive_path(line(0.0, 20.0), None, "map", goal=True).accepted
    assert loop.receive_odometry(fix(0.0, [0.0, 0.0, 0.0]), 0.0).step is not None
    loop.halt("FollowPath goal canceled")
    # The same path on reference_path (a latched re-send) keeps the robot stopped ...
    assert loop.receive_path(line(0.0, 20.0), None, "map").accepted
    assert loop.receive_odometry(fix(0.1, [0.0, 0.0, 0.0]), 0.1).reason == "halted"
    # ... a goal with it is a request to drive (before, it stayed stopped for ever).
    loop.goal_started()
    assert loop.receive_path(line(0.0, 20.0), None, "map", goal=True).accepted
    resumed = loop.receive_odometry(fix(0.2, [0.0, 0.0, 0.0]), 0.2)
    assert resumed.step is not None and resumed.command[0] > 0.0


def drive(loop: ControlLoop, state: np.ndarray, command: np.ndarray, start: float,
          seconds: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Odometry every 0.1 s of a kinematic car driven by the loop: (state, command, time)."""
    geometry = loop.settings.geometry
    time = start
    for _ in range(int(round(seconds / 0.1))):
        twist = antenna_twist(command, geometry)
        decision = loop.receive_odometry(
            Fix(int(round(time * 1e9)), "map", "gps_link", state.copy(), twist), time)
        command = decision.command
        state = rk4_step(state, command, geometry, 0.1)
        time += 0.1
    return state, command, time


def test_a_goal_after_a_cancel_starts_from_the_measured_speed():
    loop = ControlLoop(resolve())  # path_speed 2 m/s, path_acceleration_limit 1 m/s^2
    loop.goal_started()
    assert loop.receive_path(line(0.0, 100.0), None, "map", goal=True).accepted
    state, command, time = drive(loop, np.zeros(3), np.zeros(2), 0.0, 5.0)
    assert command[0] == pytest.approx(2.0, abs=0.05)
    loop.halt("FollowPath goal canceled")
    # Stopped (the plant is taken to stop at once): odometry at rest gets stops.
    for k in range(5):
        assert loop.receive_odometry(fix(time + 0.1 * k, state), time + 0.1 * k).stopped
    time += 0.5
    loop.goal_started()
    outcome = loop.receive_path(line(state[0], state[0] + 60.0), None, "map", goal=True)
    assert outcome.accepted and "continuing at 0 m/s" in outcome.message  # was 2 m/s
    speeds = []
    command = np.array([0.0, command[1]])
    for _ in range(20):
        state, command, time = drive(loop, state, command, time, 0.1)
        speeds.append(command[0])
    # The path profile's 1 m/s^2, not the 2 m/s^2 hard limit (before: 0.2 m/s a step from
    # the first, 2.0 m/s after 1 s; now 0.06, 0.15, ... 1.05 m/s after 1.1 s).
    assert speeds[10] < 1.1, speeds
    assert max(np.diff(speeds)) < 0.12, speeds


def test_a_reference_path_replaces_a_goal_unless_told_to_ignore_it():
    assert ControlLoop(resolve()).topic_path_replaces_goal  # one "newest wins" slot
    assert not ControlLoop(resolve({"reference_path_during_goal": "ignore"})
                           ).topic_path_replaces_goal
