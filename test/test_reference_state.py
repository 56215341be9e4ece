# SPDX-License-Identifier: Apache-2.0
"""A reference is a pure query: its progress along a path is a value the caller passes in."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import (
    START,
    PathProgress,
    PathReference,
    ReferenceHorizon,
    ReferenceRobot,
    TimedPathReference,
    path_reference,
)
from mpc_tracker.control.tracking_step import MpcTracker
from mpc_tracker.params import resolve
from mpc_tracker.sim.baselines import PurePursuit
from mpc_tracker.sim.scenarios import track

VALUES = resolve()
STEP = 0.1


def line_reference(length: float = 40.0) -> PathReference:
    x = np.arange(0.0, length + 0.25, 0.5)
    poses = np.column_stack((x, np.zeros_like(x), np.full(len(x), math.nan)))
    reference = path_reference(poses, None, VALUES)
    assert isinstance(reference, PathReference)
    return reference


def figure_eight() -> PathReference:
    reference = path_reference(track("figure_eight").poses, None, VALUES)
    assert isinstance(reference, PathReference) and reference.closed
    return reference


def timed_reference() -> TimedPathReference:
    x = np.linspace(0.0, 20.0, 41)
    poses = np.column_stack((x, 0.1 * x, np.full(len(x), math.nan)))
    reference = path_reference(poses, x / 2.0, VALUES)
    assert isinstance(reference, TimedPathReference)
    return reference


def robot_reference() -> ReferenceRobot:
    return ReferenceRobot(np.zeros(3), np.array([0.5, math.pi / 12]),
                          VehicleGeometry(2.5, 1.25, 0.0))


def snapshot(value: Any, depth: int = 0) -> Any:
    """A comparable copy of ``value``: arrays by their bytes, objects and closures by content."""
    assert depth < 8
    if isinstance(value, np.ndarray):
        return ("array", value.dtype.str, value.shape, value.tobytes())
    if isinstance(value, dict):
        return {key: snapshot(item, depth + 1) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return tuple(snapshot(item, depth + 1) for item in value)
    if callable(value) and getattr(value, "__closure__", None):
        return tuple(snapshot(cell.cell_contents, depth + 1) for cell in value.__closure__)
    if hasattr(value, "__dict__"):
        return (type(value).__name__, snapshot(vars(value), depth + 1))
    return value


def assert_same_horizon(first: ReferenceHorizon, second: ReferenceHorizon) -> None:
    np.testing.assert_array_equal(first.states, second.states)
    np.testing.assert_array_equal(first.inputs, second.inputs)
    assert (first.progress_m == second.progress_m
            or (math.isnan(first.progress_m) and math.isnan(second.progress_m)))
    assert first.goal_reached == second.goal_reached
    assert first.warning == second.warning
    assert first.progress == second.progress
    assert first == second


def test_horizons_compare_by_value():
    horizon = line_reference().horizon(0.0, np.array([20.0, 0.0, 0.0]), 5, STEP)
    assert horizon == ReferenceHorizon(horizon.states.copy(), horizon.inputs.copy(),
                                       horizon.progress_m, progress=horizon.progress)
    assert horizon != ReferenceHorizon(horizon.states + 1e-12, horizon.inputs,
                                       horizon.progress_m, progress=horizon.progress)
    assert horizon != ReferenceHorizon(horizon.states, horizon.inputs, horizon.progress_m)


def calls(reference: Any) -> list[tuple[float, np.ndarray, PathProgress]]:
    """Horizon queries on ``reference``'s path: on it, off it, after progress, and a bad one."""
    if isinstance(reference, ReferenceRobot):
        states = reference.state_at(np.array([0.0, 2.0]))
    elif isinstance(reference, TimedPathReference):
        states = reference.state_at(np.array([0.0, 4.0]))
    else:
        states = reference.states_along(np.array([0.3 * reference.path.length, 12.0]))
    return [
        (0.0, states[0], START),
        (3.0, states[1] + [0.1, -0.2, 0.05], PathProgress(11.0, 2.5, 1.0)),
        (4.0, states[1] + [0.0, 20.0, 0.0], PathProgress(12.0, 3.9, 0.0)),  # off the path
        (5.0, np.array([math.nan, 0.0, 0.0]), PathProgress(12.0, 4.0, 0.5)),  # not a state
    ]


@pytest.mark.parametrize("make", [figure_eight, line_reference, timed_reference,
                                  robot_reference])
def test_horizon_is_pure_same_arguments_same_answer_and_the_reference_is_unchanged(make):
    reference = make()
    queries = calls(reference)
    before = snapshot(vars(reference) if hasattr(reference, "__dict__") else reference)
    answers = [reference.horizon(t, s, 10, STEP, p) for t, s, p in queries]
    # Again, in reverse order: no answer depends on an earlier call.
    again = [reference.horizon(t, s, 10, STEP, p) for t, s, p in reversed(queries)][::-1]
    for first, second in zip(answers, again, strict=True):
        assert_same_horizon(first, second)
    after = snapshot(vars(reference) if hasattr(reference, "__dict__") else reference)
    assert after == before


def test_a_fresh_reference_answers_as_a_used_one():
    """A reference that answered other queries first gives the same answer as a new one."""
    used, fresh = figure_eight(), figure_eight()
    for t, s, p in calls(used):
        used.horizon(t, s, 10, STEP, p)
    for t, s, p in calls(fresh):
        assert_same_horizon(used.horizon(t, s, 10, STEP, p), fresh.horizon(t, s, 10, STEP, p))


@pytest.mark.parametrize("make", [timed_reference, robot_reference])
def test_timed_references_return_the_progress_passed_in(make):
    reference = make()
    for t, s, p in calls(reference):
        assert reference.horizon(t, s, 10, STEP, p).progress is p


def test_path_progress_records_where_when_and_since_when():
    reference = line_reference()
    on_path = np.array([20.0, 0.0, 0.0])
    first = reference.horizon(7.0, on_path, 10, STEP)  # START by default
    assert first.progress == PathProgress(pytest.approx(20.0), 7.0, 7.0)
    later = reference.horizon(7.5, on_path + [0.3, 0.0, 0.0], 10, STEP, first.progress)
    assert later.progress == PathProgress(pytest.approx(20.3), 7.5, 7.0)  # the ramp goes on
    off = reference.horizon(8.0, on_path + [0.0, 9.0, 0.0], 10, STEP, later.progress)
    assert off.warning and off.progress_m == later.progress_m
    assert off.progress == PathProgress(later.progress.arc_m, 8.0, None)  # stopped: no ramp
    back = reference.horizon(8.5, on_path + [0.4, 0.0, 0.0], 10, STEP, off.progress)
    assert back.progress == PathProgress(pytest.approx(20.4), 8.5, 8.5)  # ramps up again


@pytest.mark.parametrize("since", [0.0, 0.5, 1.0])
def test_the_ramp_starts_at_the_given_ramp_start(since):
    """On a straight at cruise profile the reference speed is the ramp's: rate * elapsed."""
    reference = line_reference()
    rate = VALUES["path_acceleration_limit"]
    time = 10.0
    progress = PathProgress(20.0, time - 0.05, time - since)
    horizon = reference.horizon(time, np.array([20.0, 0.0, 0.0]), 5, STEP, progress)
    assert horizon.progress.ramp_start == time - since
    steps = np.diff(horizon.states[:, 0])
    # The midpoint rule through the ramp speed rate * (elapsed + dt / 2), below cruise speed.
    expected = STEP * rate * (since + STEP * (np.arange(5) + 0.5))
    np.testing.assert_allclose(steps, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(horizon.inputs[:, 0], expected / STEP, rtol=1e-6)


def test_ramp_long_started_drives_at_the_profile_speed():
    reference = line_reference()
    progress = PathProgress(20.0, 9.95, -100.0)
    horizon = reference.horizon(10.0, np.array([20.0, 0.0, 0.0]), 5, STEP, progress)
    np.testing.assert_allclose(horizon.inputs[:, 0], VALUES["path_speed"], rtol=1e-6)


def test_progress_passed_in_picks_the_branch_at_the_figure_eight_crossing():
    reference = figure_eight()
    length = reference.path.length
    # The crossing is at s = 0 (= L) and s = L / 2; stand on it heading along branch 2.
    crossing = reference.states_along(np.array([0.5 * length]))[0]
    assert np.hypot(*crossing[:2]) < 1e-6
    on_branch_2 = PathProgress(0.5 * length - 0.5, 19.9, 0.0)
    on_branch_1 = PathProgress(length - 0.5, 19.9, 0.0)
    second = reference.horizon(20.0, crossing, 10, STEP, on_branch_2)
    first = reference.horizon(20.0, crossing, 10, STEP, on_branch_1)
    assert second.progress_m == pytest.approx(0.5 * length, abs=0.01)
    assert first.progress_m == pytest.approx(length, abs=0.01)  # a lap on: unrolled
    # The references follow different branches: their headings differ by about 90 degrees.
    turn = math.remainder(first.states[0, 2] - second.states[0, 2], 2.0 * math.pi)
    assert abs(turn) > 1.0
    assert second.states[0, 2] == pytest.approx(crossing[2], abs=1e-6)


def test_tracker_keeps_the_progress_and_a_new_reference_starts_from_none():
    reference = line_reference()
    settings = MpcSettings.from_parameters(VALUES)
    tracker = MpcTracker(settings, reference)
    assert tracker.progress == START
    tracker.start_from(np.zeros(2))
    tracker.step(0.0, np.array([5.0, 0.0, 0.0]))
    step = tracker.step(0.1, np.array([5.05, 0.0, 0.0]))
    assert step.reference is not None and tracker.progress == step.reference.progress
    assert tracker.progress == PathProgress(pytest.approx(5.05), 0.1, 0.0)
    tracker.start_from(np.zeros(2))  # a restart after a stop keeps the progress
    assert tracker.progress.arc_m == pytest.approx(5.05)
    tracker.set_reference(line_reference())
    assert tracker.progress == START


def test_trackers_sharing_a_reference_do_not_disturb_each_other():
    """Each tracker's progress is its own: one tracker's steps do not move the other's."""
    reference = figure_eight()
    settings = MpcSettings.from_parameters(VALUES)
    length = reference.path.length
    states = reference.states_along(np.linspace(0.4 * length, 0.6 * length, 40))
    alone = PurePursuit(settings, figure_eight())
    a, b = MpcTracker(settings, reference), PurePursuit(settings, reference)
    for tracker in (alone, a, b):
        tracker.start_from(np.zeros(2))
    for k, state in enumerate(states):
        time = 0.5 * k
        a.step(time, reference.states_along(np.array([0.1 * k]))[0])  # elsewhere on the path
        expected, got = alone.step(time, state), b.step(time, state)
        np.testing.assert_array_equal(got.command, expected.command)
        assert b.progress == alone.progress
