# SPDX-License-Identifier: Apache-2.0
"""Real path inputs: surveyed, huge, dense or undrivable paths never crash, crawl or block."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mpc_tracker.control.reference import PathError, path_reference
from mpc_tracker.params import resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.surveys import follow_survey, survey


def _survey_loop(seed: int) -> np.ndarray:
    """A 10 m circle surveyed every 0.1-1.5 m, 5 cm jitter, a tenth of the fixes repeated."""
    rng = np.random.default_rng(seed)
    s = np.cumsum(rng.uniform(0.1, 1.5, 200))
    s = s[s < 2 * np.pi * 10]
    true = np.c_[10 * np.sin(s / 10), 10 * (1 - np.cos(s / 10))]
    repeat = rng.choice(len(true), 20)
    true = np.insert(true, repeat, true[repeat], axis=0)
    xy = true + rng.normal(0.0, 0.05, true.shape)
    return np.c_[xy, np.full(len(xy), np.nan)]


@pytest.mark.parametrize("smoothing", [0.0, 0.5])
def test_jittered_survey_loop_gives_a_reference_not_an_index_error(smoothing):
    """Was an IndexError from np.gradient (the path cut to one sample at a noise spike)."""
    for seed in (0, 2, 4):
        reference = path_reference(_survey_loop(seed), None,
                                   resolve({"path_smoothing": smoothing}))
        assert reference.path.length > 1.0


def test_two_poses_ten_thousand_km_apart_are_refused_before_allocating():
    """Was an OOM kill (24 GB resident): 4e8 spline samples."""
    poses = np.array([[0.0, 0.0, np.nan], [1e7, 0.0, np.nan]])
    start = time.perf_counter()
    with pytest.raises(PathError, match="path_max_samples"):
        path_reference(poses, None, resolve())
    assert time.perf_counter() - start < 0.5


def test_too_many_poses_are_refused_naming_the_limit():
    poses = np.zeros((11, 3))
    with pytest.raises(PathError, match="path_max_poses 10"):
        path_reference(poses, None, resolve({"path_max_poses": 10}))


def _wave(count: int, length: float) -> np.ndarray:
    x = np.linspace(0.0, length, count)
    return np.c_[x, 5.0 * np.sin(x / length * 6.0 * np.pi), np.full(count, np.nan)]


def test_dense_paths_are_checked_without_per_waypoint_loops():
    """Was 0.55 s of 0.75 s for 20,000 poses: Python loops in the cusp and duplicate checks."""
    from mpc_tracker.control.path_waypoints import distinct_points, find_cusp

    xy = _wave(20_000, 2000.0)[:, :2]
    start = time.perf_counter()
    assert find_cusp(xy) is None and len(distinct_points(xy)) == 20_000
    assert time.perf_counter() - start < 0.15


def test_switchback_is_followed_round_its_hairpin_with_one_report():
    """Was a stop 140 m before the end at the 0.21 m-radius turn."""
    run = run_track("switchback", resolve(), "mpc", 2.0)
    notes = [note for note in run.reference.notes if "cannot drive it" in note]
    assert len(notes) == 1 and "radius 0.212 m" in notes[0] and "s = 280.7 m" in notes[0]
    assert run.metrics["goal_reached"]
    original = path_reference(run.waypoints, None, resolve({"undrivable_turn": "stop"}))
    assert "stopped before the turn" in original.end_warning
    # Cross-track to the original course: within the antenna's tightest radius (4.51 m).
    from mpc_tracker.control.path_geometry import build_geometry
    from mpc_tracker.control.path_search import distance_to_polyline
    course = build_geometry(run.waypoints, 0.1)
    errors = distance_to_polyline(course.xy, run.log.array("states")[:, :2])
    assert errors.max() < 4.51
    assert math.sqrt(np.mean(errors**2)) < 1.0


@pytest.mark.parametrize("seed", [0, 1, 3])
@pytest.mark.parametrize("shape", ["circle", "s_curve", "figure_eight", "lane_change"])
def test_surveyed_tracks_are_followed_to_within_the_noise(shape, seed):
    """5 cm jitter, 0.1-1.5 m spacing, repeats: cross-track to the true path of that order.

    Seeds 1 and 3 of the loops were refused (a curvature spike at the seam of the loop read
    as a turn too tight to drive at its start). The figure eight's tightest turn (4.18 m) is
    a little tighter than the antenna's (4.51 m): the controller cuts it by centimetres,
    within these bounds.
    """
    result = follow_survey(survey(shape, seed))
    assert result["finished"], result
    assert result["cross_track_rms_m"] < 0.08, result
    assert result["cross_track_max_m"] < 0.2, result
    assert 0.02 < result["estimated_noise_m"] < 0.1, result


def test_a_conditioned_loop_joins_at_its_seam_without_a_kink():
    """A spline that is not periodic smoothed the loop's ends a lap apart: 0.2-1.5 1/m at s = 0."""
    from mpc_tracker.control.path_geometry import build_geometry

    for seed in range(8):
        path = build_geometry(survey("circle", seed).poses[:, :2], 0.1, condition=True)
        assert path.closed and 0.02 < path.noise < 0.1
        assert np.abs(path.curvature).max() < 0.2, (seed, np.abs(path.curvature).max())  # 0.1


def test_long_surveys_are_smoothed_in_blocks_without_a_kink_between_them(monkeypatch):
    """Blocks fitted separately met with a step: up to 0.55 1/m on a path bending 0.002 1/m."""
    from mpc_tracker.control import path_geometry, path_waypoints

    monkeypatch.setattr(path_waypoints, "CONDITION_BLOCK", 300)
    for seed in range(4):
        rng = np.random.default_rng(seed)
        s = np.cumsum(rng.uniform(0.1, 1.5, 1500))
        xy = np.c_[s, 20.0 * np.sin(s / 100.0)] + rng.normal(0.0, 0.05, (1500, 2))
        path = path_geometry.build_geometry(xy, 0.1, closed=False, condition=True)
        assert np.abs(path.curvature).max() < 0.05, (seed, np.abs(path.curvature).max())


def test_the_jitter_estimate_is_not_inflated_by_the_bend_of_a_curve():
    """The chord between two neighbours missed a 10 m circle by its sagitta: 5 cm read 5.8."""
    from mpc_tracker.control.path_waypoints import distinct_points, waypoint_noise

    estimates = []
    for seed in range(20):
        xy = survey("circle", seed).poses[:, :2]
        estimates.append(waypoint_noise(xy[distinct_points(xy)]))
    assert 0.045 < np.mean(estimates) < 0.055, np.mean(estimates)


def test_clean_tracks_are_not_conditioned():
    from mpc_tracker.sim.scenarios import TRACKS, track

    for name in TRACKS:
        assert path_reference(track(name).poses, None, resolve()).path.noise == 0.0


_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e3, 1e3),
    st.floats(-1e-3, 1e-3),
    st.sampled_from([0.0, 1e300, -1e300, 1e7, 1.0000001e7]),
)


@st.composite
def _poses(draw: st.DrawFn) -> np.ndarray:
    count = draw(st.integers(0, 40))
    kind = draw(st.sampled_from(["random", "walk", "tiny", "duplicates"]))
    if kind == "random":
        rows = [[draw(_numbers), draw(_numbers), draw(_numbers)] for _ in range(count)]
        return np.array(rows, dtype=float).reshape(count, 3)
    step = {"walk": 1.0, "tiny": 1e-4, "duplicates": 0.0}[kind]
    seed = draw(st.integers(0, 2**16))
    rng = np.random.default_rng(seed)
    xy = np.cumsum(rng.normal(0.0, 1.0, (count, 2)) * step + [step, 0.0], axis=0)
    if kind == "duplicates" and count:
        xy = np.repeat(xy + np.arange(count)[:, None] * 0.5, 2, axis=0)
    return np.c_[xy, np.full(len(xy), np.nan)]


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(poses=_poses(),
       timed=st.booleans(),
       resolution=st.sampled_from([0.005, 0.1, 2.0]),
       smoothing=st.sampled_from([0.0, 0.5]),
       mode=st.sampled_from(["follow", "stop"]))
def test_fuzzed_paths_give_a_reference_or_a_one_line_path_error(poses, timed, resolution,
                                                                smoothing, mode):
    values = resolve({"path_resolution": resolution, "path_smoothing": smoothing,
                      "undrivable_turn": mode, "path_max_samples": 200_000})
    stamps = np.arange(len(poses), dtype=float) if timed else None
    try:
        reference = path_reference(poses, stamps, values)
    except PathError as error:
        message = str(error)
        assert "\n" not in message and len(message) < 300, message
        return
    horizon = reference.horizon(0.0, np.array([*reference.path.xy[0], 0.0]), 10, 0.1)
    assert np.all(np.isfinite(horizon.states)) and np.all(np.isfinite(horizon.inputs))
