# SPDX-License-Identifier: Apache-2.0
"""Parameter changes and the path: which ones rebuild it, and a rebuild built elsewhere.

The controller node builds the rebuilt path in its worker process and swaps it in with the
new values; offline callers (the CLI, replay-check) rebuild at once. Both must give the same
commands, and only the parameters the path is built from may rebuild it.
"""

from __future__ import annotations

import numpy as np
import pytest
from loop_helpers import STEP, on_path_fix, started_loop

import mpc_tracker.control.control_loop as loop_module
from mpc_tracker.control.control_loop import ControlLoop, path_rebuild_needed, prepare_path
from mpc_tracker.params import resolve


@pytest.fixture
def values() -> dict:
    return resolve({})


@pytest.mark.parametrize(("name", "value"), [
    ("path_resolution", 0.05), ("path_speed", 1.5), ("path_smoothing", 0.2),
    ("wheelbase", 2.0), ("steering_limit", 0.4), ("lateral_acceleration_limit", 1.0),
    ("path_max_samples", 500_000),
])
def test_a_parameter_the_path_is_built_from_needs_a_rebuild(values, name, value):
    assert values[name] != value
    assert path_rebuild_needed(values, {**values, name: value})


@pytest.mark.parametrize(("name", "value"), [
    ("horizon_steps", 12), ("solver_tolerance", 1e-6), ("odom_timeout", 0.8),
    ("solver_max_iterations", 100), ("diagnostics_period", 0.5),
])
def test_a_parameter_of_the_tracker_only_needs_none(values, name, value):
    assert values[name] != value
    assert not path_rebuild_needed(values, {**values, name: value})


def driven(values: dict, steps: int = 40) -> ControlLoop:
    loop = started_loop(values)
    for k in range(steps):
        loop.receive_odometry(on_path_fix(loop, k * STEP, speed=loop.command[0]), k * STEP)
    assert loop.command[0] > 1.0
    return loop


def test_a_tracker_parameter_change_does_not_rebuild_the_path(values, monkeypatch):
    loop = driven(values)
    reference = loop.tracker.reference
    assert not loop.path_rebuild_needed({**values, "horizon_steps": 12})
    built = []
    monkeypatch.setattr(loop_module, "prepare_path",
                        lambda *a, **k: built.append(a) or prepare_path(*a, **k))
    loop.set_parameters({**values, "horizon_steps": 12})
    assert not built and loop.tracker.reference is reference
    assert loop.settings.horizon_steps == 12


def test_the_loop_drives_on_until_the_rebuilt_path_is_swapped_in_as_a_replan(values):
    new = {**values, "path_resolution": 0.02}
    loop, offline = driven(values), driven(values)
    assert loop.path_rebuild_needed(new) and not ControlLoop(values).path_rebuild_needed(new)
    old_reference = loop.tracker.reference
    poses = loop._path.poses
    prepared = prepare_path(poses, None, "map", new)  # the worker's job, with the new values
    # Meanwhile the loop drives on, on the previous path with the previous values.
    for k in range(40, 45):
        decision = loop.receive_odometry(on_path_fix(loop, k * STEP, speed=loop.command[0]),
                                         k * STEP)
        offline.receive_odometry(on_path_fix(offline, k * STEP, speed=offline.command[0]),
                                 k * STEP)
        assert decision.step is not None and loop.tracker.reference is old_reference
    assert loop.values["path_resolution"] == values["path_resolution"]
    before = loop.command.copy()
    outcome = loop.set_parameters(new, prepared)
    offline.set_parameters(new)  # built at once, as the CLI and replay-check do
    assert outcome.accepted and "continuing at" in outcome.message  # a replan
    assert loop.tracker.reference is prepared.reference
    spacing = np.diff(loop.tracker.reference.path.s)
    assert np.median(spacing) == pytest.approx(0.02, rel=0.05)  # the new resolution
    fix = on_path_fix(loop, 4.5, speed=before[0])
    after = loop.receive_odometry(fix, 4.5)
    # The replan goes on at the robot's speed, not from rest.
    assert after.step.reference.inputs[0, 0] > 0.9 * before[0]
    # The same commands as the loop that rebuilt at once.
    np.testing.assert_array_equal(after.command, offline.receive_odometry(fix, 4.5).command)


def test_the_plan_agreement_measures_only_the_path_near_the_horizon(values):
    """On a 100,000-sample path the whole curve took 1 s per swap, on the control thread."""
    loop = started_loop(values)
    reference = loop.tracker.reference
    rng = np.random.default_rng(3)
    xy = reference.path.xy
    for start in rng.integers(0, len(xy) - 21, 20):
        points = xy[start:start + 21] + rng.normal(0.0, 0.03, (21, 2))
        full = reference.cross_track_distance(points)
        near = reference.cross_track_distance(points, within=0.05)
        np.testing.assert_array_equal(near[full <= 0.05], full[full <= 0.05])
        assert np.all(near[full > 0.05] > 0.05)
    far = reference.cross_track_distance(np.array([[1e4, 1e4]]), within=0.05)
    assert np.isinf(far).all()
