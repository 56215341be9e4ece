# SPDX-License-Identifier: Apache-2.0
"""Nav2's goal and progress checks in the control loop, without ROS (issue 21).

The goal: where the path's stop condition holds (``goal_tolerance`` along it), the antenna
within ``xy_goal_tolerance`` of the last pose and the vehicle's heading within
``yaw_goal_tolerance`` of its orientation; stateful as Nav2's; a robot stopped there outside
them is reported (NO_VALID_CONTROL), not retried. Progress: a robot the path asks to move that
has not moved ``required_movement_radius`` in ``movement_time_allowance`` is stopped
(FAILED_TO_MAKE_PROGRESS); a cusp's steering at rest is no lack of progress.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_tracker.control.control_loop import SUCCEEDED, ControlLoop, Fix
from mpc_tracker.control.goal_checks import GoalChecker
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.tracking_step import STEERING_AT_CUSP
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import defaults, resolve
from mpc_tracker.sim.manoeuvres import MANOEUVRES, manoeuvre_poses
from mpc_tracker.sim.plants import plant_from_values

HEADING = 0.5  # rad: a path heading away from +x has orientations (identity ones mean none)


def diagonal(length: float = 20.0, last_yaw: float = HEADING) -> np.ndarray:
    """A straight path at HEADING with each pose's orientation, the last one ``last_yaw``."""
    s = np.arange(0.0, length + 1e-9, 0.5)
    poses = np.column_stack([s * math.cos(HEADING), s * math.sin(HEADING),
                             np.full_like(s, HEADING)])
    poses[-1, 2] = last_yaw
    return poses


def odometry(time: float, state, twist=(0.0, 0.0, 0.0)) -> Fix:
    return Fix(int(round(time * 1e9)), "map", "gps_link", np.asarray(state, dtype=float),
               tuple(twist))


def drive(loop: ControlLoop, start: np.ndarray, seconds: float, speed_bias: float = 0.0):
    """The kinematic plant driven by the loop at 10 Hz: its decisions and goal reports.

    ``speed_bias`` (m/s): what the odometry's wheel speed reads above the plant's.
    """
    plant = plant_from_values(loop.values, loop.settings.geometry, start)
    decisions, reports = [], []
    for k in range(int(round(seconds / 0.1))):
        twist = antenna_twist(np.array([plant.speed + speed_bias, plant.steering]),
                              loop.settings.geometry)
        decision = loop.receive_odometry(odometry(0.1 * k, plant.measure(), twist), 0.1 * k)
        decisions.append(decision)
        reports.append(loop.goal_report(decision))
        plant.command(decision.command)
        plant.advance(0.1)
    return decisions, reports


def outcomes(reports) -> list[str]:
    return [report.outcome for report in reports if report.outcome]


def goal_loop(poses: np.ndarray, **values) -> ControlLoop:
    loop = ControlLoop(resolve(values))
    loop.goal_started()
    assert loop.receive_path(poses, None, "map", goal=True).accepted
    return loop


# -- the goal check ------------------------------------------------------------------------
def test_the_goal_and_progress_parameters_have_nav2s_names_and_defaults():
    values = defaults()
    assert (values["xy_goal_tolerance"], values["yaw_goal_tolerance"]) == (0.25, 0.25)
    assert values["goal_check_stateful"] is True
    assert (values["required_movement_radius"], values["movement_time_allowance"]) == (0.5, 10.0)
    assert values["goal_tolerance"] == 0.1  # the stop condition along the path, as before


@pytest.mark.parametrize("stateful", [True, False])
def test_within_xy_but_heading_off_latches_the_position_and_reports_the_heading(stateful):
    checker = GoalChecker(np.array([10.0, 5.0, 1.0]), 0.25, 0.25, stateful)
    first = checker.check(np.array([10.1, 5.0, 1.4]))
    assert not first.reached and first.position_latched
    assert first.heading_error == pytest.approx(0.4)
    assert "heading +0.4 rad off" in first.describe(checker)
    assert "m from the goal" not in first.describe(checker)  # only the heading is wrong
    # The position estimate jumps 0.4 m away while the heading comes right.
    later = checker.check(np.array([10.4, 5.0, 1.1]))
    assert later.reached is stateful
    assert later.position_latched is stateful


def test_a_goal_with_its_heading_is_reached_as_before():
    loop = goal_loop(diagonal())
    decisions, reports = drive(loop, diagonal()[0], 20.0)
    assert outcomes(reports)[:1] == [SUCCEEDED]
    end = next(d for d in decisions if d.step is not None and d.step.status == "goal_reached")
    assert end.values["goal"] == "reached"
    assert end.values["goal_position_error_m"] < 0.25
    assert abs(end.values["goal_heading_error_rad"]) < 0.05


def test_a_last_orientation_the_car_cannot_reach_is_reported_once_stopped_not_retried():
    poses = diagonal(last_yaw=HEADING + 0.6)  # the path ends straight, its goal turned 0.6 rad
    loop = goal_loop(poses)
    decisions, reports = drive(loop, poses[0], 20.0)
    ended = [k for k, report in enumerate(reports) if report.outcome]
    assert ended, "the goal never ended"
    first = ended[0]
    assert reports[first].outcome == "NO_VALID_CONTROL"
    assert "heading -0.6 rad off" in reports[first].message
    assert "yaw_goal_tolerance 0.25" in reports[first].message
    assert decisions[first].reason == "goal_missed" and decisions[first].level == "error"
    # Judged only at rest: the steps at the end before it were rolling to a stop.
    at_end = [k for k, d in enumerate(decisions)
              if d.step is not None and d.step.status == "goal_reached"]
    assert at_end[0] < first and decisions[at_end[0]].values["goal"] == "stopping"
    # Not retried: the robot stays stopped, and the verdict stays the same.
    assert all(d.command[0] == 0.0 for d in decisions[first:])
    assert set(outcomes(reports[first:])) == {"NO_VALID_CONTROL"}


@pytest.mark.parametrize("bias", [0.15, -0.15])
def test_an_unreachable_goal_is_reported_at_rest_with_a_biased_wheel_speed(bias):
    # Judged on the raw wheel speed, a car at rest read 0.15 m/s: "stopping" for ever, the
    # goal never ended. Now at rest as a cusp judges it: the learnt bias out.
    poses = diagonal(last_yaw=HEADING + 0.6)
    loop = goal_loop(poses)
    decisions, reports = drive(loop, poses[0], 20.0, speed_bias=bias)
    ended = [k for k, report in enumerate(reports) if report.outcome]
    assert ended, "the goal never ended"
    assert reports[ended[0]].outcome == "NO_VALID_CONTROL"
    assert decisions[ended[0]].reason == "goal_missed"
    assert all(d.command[0] == 0.0 for d in decisions[ended[0] - 1:])  # judged at rest


def test_a_robot_stopped_at_the_end_but_beside_it_is_reported_with_the_distance():
    loop = goal_loop(diagonal())
    end = diagonal()[-1]
    beside = end + np.array([-0.3 * math.sin(HEADING), 0.3 * math.cos(HEADING), 0.0])
    # At rest takes CUSP_STOP_HOLD_S of slow odometry (one noisy wheel speed is no stop).
    first = loop.goal_report(loop.receive_odometry(odometry(0.0, beside), 0.0))
    assert not first.outcome
    report = loop.goal_report(loop.receive_odometry(odometry(0.1, beside), 0.1))
    assert report.outcome == "NO_VALID_CONTROL"
    assert "0.3 m from the goal (xy_goal_tolerance 0.25 m)" in report.message
    # Within goal_tolerance along the path and within xy_goal_tolerance: reached, as before.
    loop = goal_loop(diagonal())
    near = end + np.array([-0.2 * math.sin(HEADING), 0.2 * math.cos(HEADING), 0.0])
    assert loop.goal_report(loop.receive_odometry(odometry(0.0, near), 0.0)).outcome == SUCCEEDED


def test_a_reverse_final_segment_is_judged_by_the_vehicles_heading():
    poses = manoeuvre_poses(MANOEUVRES["straight_reverse"], VehicleGeometry(2.5, 1.25, 0.0),
                            heading=0.3, orientations=True)  # poses face against the travel
    loop = goal_loop(poses, allow_reversing=True)
    decisions, reports = drive(loop, poses[0], 25.0)
    assert outcomes(reports)[:1] == [SUCCEEDED]
    end = next(d for d in decisions if d.step is not None and d.step.status == "goal_reached")
    assert min(d.command[0] for d in decisions) < -0.5  # it drove backwards
    # The vehicle faces the last pose's orientation, not its travel (pi off that).
    assert abs(end.values["goal_heading_error_rad"]) < 0.05


def test_a_path_without_orientations_has_no_goal_heading():
    poses = diagonal()
    poses[:, 2] = 0.0  # NavFn's identity orientations
    poses[-1, 2] = HEADING + 1.0  # the goal's orientation, which the geometry does not end with
    loop = goal_loop(poses)
    decisions, reports = drive(loop, np.array([0.0, 0.0, HEADING]), 20.0)
    assert outcomes(reports)[:1] == [SUCCEEDED]


# -- the progress check --------------------------------------------------------------------
def held_in_place(loop: ControlLoop, seconds: float, start: float = 0.0,
                  state=(0.0, 0.0, HEADING)):
    """The same antenna pose with advancing stamps at 10 Hz: a robot that does not move."""
    decisions = []
    for k in range(int(round(seconds / 0.1))):
        time = start + 0.1 * k
        decisions.append(loop.receive_odometry(odometry(time, state), time))
    return decisions


def test_a_robot_held_in_place_stops_after_movement_time_allowance_not_before():
    loop = goal_loop(diagonal())
    decisions = held_in_place(loop, 12.0)
    stops = [k for k, d in enumerate(decisions) if d.reason == "progress"]
    assert stops == [101]  # the first odometry more than 10 s after the first, once
    assert all(d.command[0] > 0.0 for d in decisions[1:101])  # asked to move until then
    stop = decisions[101]
    assert stop.command[0] == 0.0 and stop.level == "warn"
    assert "moved less than 0.5 m (required_movement_radius) in 10.1 s" in stop.message
    report = loop.goal_report(stop)
    assert report.outcome == "FAILED_TO_MAKE_PROGRESS" and report.message == stop.message
    # Stopped until a new path: a goal with it drives again, with a new allowance.
    assert all(d.reason == "halted" and d.command[0] == 0.0 for d in decisions[102:])
    loop.goal_started()
    assert loop.receive_path(diagonal(), None, "map", goal=True).accepted
    again = held_in_place(loop, 5.0, start=12.0)
    assert again[0].command[0] > 0.0 and not any(d.reason for d in again)


def test_the_no_progress_stop_is_reproduced_by_replaying_the_odometry():
    first, second = goal_loop(diagonal()), goal_loop(diagonal())
    for one, other in zip(held_in_place(first, 11.0), held_in_place(second, 11.0),
                          strict=True):
        assert np.array_equal(one.command, other.command) and one.reason == other.reason


def test_replans_do_not_restart_the_allowance():
    loop = goal_loop(diagonal())
    decisions = []
    for second in range(12):  # Nav2 replans at 1 Hz: a new goal, a slightly other path
        loop.goal_started()
        assert loop.receive_path(diagonal(20.0 + 0.1 * second), None, "map", goal=True).accepted
        decisions += held_in_place(loop, 1.0, start=float(second))
    assert [k for k, d in enumerate(decisions) if d.reason == "progress"] == [101]


@pytest.mark.parametrize(("speed", "stopped"), [(0.06, False), (0.04, True)])
def test_a_slow_robot_is_stopped_only_when_it_moves_less_than_the_radius(speed, stopped):
    loop = goal_loop(diagonal())
    direction = np.array([math.cos(HEADING), math.sin(HEADING), 0.0])
    reasons = []
    for k in range(250):  # 25 s at `speed` whatever it is told (a car pulling a load uphill)
        state = np.array([0.0, 0.0, HEADING]) + 0.1 * k * speed * direction
        reasons.append(loop.receive_odometry(odometry(0.1 * k, state), 0.1 * k).reason)
    assert ("progress" in reasons) is stopped
    if stopped:
        assert reasons.index("progress") == 101


def test_a_speed_limit_too_slow_to_move_the_radius_in_time_is_no_lack_of_progress():
    loop = goal_loop(diagonal())
    assert loop.receive_speed_limit(1.0, True, 0).accepted  # 1 % of 2 m/s: 0.02 m/s
    direction = np.array([math.cos(HEADING), math.sin(HEADING), 0.0])
    reasons = []
    for k in range(250):  # 25 s creeping at the limit: 0.2 m in 10 s, 0.5 m only in 25 s
        state = np.array([0.0, 0.0, HEADING]) + 0.1 * k * 0.02 * direction
        decision = loop.receive_odometry(odometry(0.1 * k, state), 0.1 * k)
        reasons.append(decision.reason)
    assert decision.step is not None and 0.0 < decision.command[0] <= 0.021
    assert "progress" not in reasons
    assert loop.receive_speed_limit(0.0, True, 25_000_000_000).accepted  # lifted: checked again
    held = held_in_place(loop, 12.0, start=25.0, state=state)
    assert "progress" in [d.reason for d in held]


def test_a_cusps_steering_at_rest_longer_than_the_allowance_is_no_lack_of_progress():
    # A slow steering rate: at the first cusp the wheels turn 0.7 rad at rest for over 3 s,
    # longer than the 2 s allowed to move 0.5 m.
    poses = manoeuvre_poses(MANOEUVRES["three_point_turn"], VehicleGeometry(2.5, 1.25, 0.0),
                            heading=0.3, orientations=True)
    loop = goal_loop(poses, allow_reversing=True, steering_rate_limit=0.2,
                     movement_time_allowance=2.0)
    start = loop.tracker.reference.segments[0].states_along(np.array([0.0]))[0]
    decisions, reports = drive(loop, start, 35.0)
    statuses = [d.step.status if d.step is not None else d.reason for d in decisions]
    longest = run = 0
    for status in statuses:
        run = run + 1 if status == STEERING_AT_CUSP else 0
        longest = max(longest, run)
    assert longest * 0.1 > 2.5
    assert "progress" not in statuses
    assert outcomes(reports)[:1] == [SUCCEEDED]
