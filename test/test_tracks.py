# SPDX-License-Identifier: Apache-2.0
"""The standard tracks, closed loop with noise and delay: MPC against the baselines."""

import math

import numpy as np
import pytest

from mpc_tracker.control.path_detours import tightest_turns
from mpc_tracker.control.reference import PathError, path_reference
from mpc_tracker.params import resolve
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.scenarios import SWITCHBACK_WAYPOINTS, TRACKS, track
from mpc_tracker.sim.simulation import Plant, PlantOptions, run_closed_loop

NOISY = PlantOptions(gps_noise_std=0.02, actuation_delay=0.1, seed=3)
OPEN_TRACKS = ("lane_change", "s_curve", "switchback")


def test_standard_tracks_are_the_named_shapes():
    values = resolve()
    closed = {name: path_reference(track(name).poses, None, values).closed for name in TRACKS}
    assert closed == {"circle": True, "figure_eight": True, "lane_change": False,
                      "s_curve": False, "switchback": False}
    circle = path_reference(track("circle").poses, None, values)
    assert circle.path.length == pytest.approx(2 * math.pi * 10.0, rel=1e-4)
    assert np.allclose(circle.path.curvature, 0.1, atol=1e-4)
    lane = track("lane_change").poses
    assert lane[:, 1].max() == pytest.approx(3.5) and lane[-1, 1] == pytest.approx(0.0)
    switchback = track("switchback").poses[:, :2]
    for point in SWITCHBACK_WAYPOINTS:  # the spline runs through every waypoint
        assert np.hypot(*(switchback - point).T).min() < 0.06


def test_switchback_hairpin_is_beyond_any_car_with_30_degree_steering():
    """The cubic spline turns with a 0.21 m radius at (75, 30): with 'stop', stopped before it."""
    values = resolve({"undrivable_turn": "stop"})
    reference = path_reference(track("switchback").poses, None, values)
    left, right = tightest_turns(reference.settings.geometry, values["steering_limit"])
    assert 1 / left == pytest.approx(4.51, abs=0.01)
    assert "radius 0.21 m" in reference.end_warning
    assert "stopped before the turn" in reference.end_warning
    assert np.hypot(*(reference.path.xy[-1] - (75.0, 30.0))) < 1.0


@pytest.mark.parametrize("name", list(TRACKS))
def test_mpc_follows_every_track_closely(name):
    """GPS noise 0.02 m, 0.1 s actuation delay, 1, 3 and 5 m/s; how it compares with the
    baselines is measured and reported by ``mpc-tracker compare``, every row, not asserted."""
    values = resolve()
    for speed in (1.0, 3.0, 5.0):
        mpc = run_track(name, values, "mpc", speed, NOISY).metrics
        context = (name, speed, round(mpc["cross_track_rms_m"], 4))
        assert mpc["cross_track_rms_m"] <= 0.05, context
        assert mpc["cross_track_max_m"] <= 0.25, context
        assert mpc["constraint_violations"] == 0 and mpc["solver_failures"] == 0, context
        # End of an open path (the switchback round a drivable curve at its hairpin), or a lap.
        assert mpc["goal_reached"], context
        # The speed is the requested one unless the lateral limit caps it (circle: 4.47).
        cap = math.sqrt(2.0 * 10.0) if name == "circle" else math.inf
        assert mpc["top_speed_m_s"] == pytest.approx(min(speed, cap), abs=0.05), context


def test_figure_eight_progress_never_jumps_to_the_other_branch_at_the_crossing():
    values = resolve()
    reference = path_reference(track("figure_eight").poses, None, values)
    length = reference.path.length
    # Drive the second branch through the crossing (at s = L/2) along the reference itself.
    s = np.linspace(0.4 * length, 0.6 * length, 200)
    states = reference.states_along(s)
    # First search: whole path, heading decides.
    reached = reference.horizon(0.0, states[0], 10, 0.1).progress
    progress = []
    for k, state in enumerate(states):
        horizon = reference.horizon(0.05 * k, state, 10, 0.1, reached)
        reached = horizon.progress
        progress.append(horizon.progress_m)
    crossing = np.argmin(np.hypot(*states[:, :2].T))
    assert np.hypot(*states[crossing, :2]) < 0.1  # the samples go through the crossing
    assert np.allclose(progress, s, atol=0.01)
    # Standing exactly on the crossing, heading along branch 2, after driving branch 2.
    assert reference.horizon(11.0, states[crossing], 10, 0.1, reached).progress_m == (
        pytest.approx(s[crossing], abs=0.01))


def test_figure_eight_closed_loop_progress_is_continuous_over_two_laps():
    values = resolve()
    reference = path_reference(track("figure_eight").poses, None, values)
    from mpc_tracker.control.mpc import MpcSettings
    from mpc_tracker.control.tracking_step import MpcTracker

    settings = MpcSettings.from_parameters(values)
    start = reference.states_along(np.array([0.0]))[0]
    tracker = MpcTracker(settings, reference, measurement_filter_time=0.3)
    plant = Plant(settings.geometry, start, PlantOptions(gps_noise_std=0.05, seed=1))
    log = run_closed_loop(tracker, plant, 2.0 * reference.path.length / 2.0 + 10.0)
    progress = np.array([step.reference.progress_m for step in log.steps])
    assert progress[-1] > 2.0 * reference.path.length  # two laps, through the crossing 4 times
    assert np.all(np.diff(progress) < 0.5) and np.all(np.diff(progress) > -0.2)


def test_delay_compensation_removes_the_error_a_delay_causes():
    values = resolve({"measurement_filter_time": 0.0})
    delayed = PlantOptions(actuation_delay=0.2)
    blind = run_track("lane_change", values, "mpc", 5.0, delayed, compensate_delay=False)
    compensated = run_track("lane_change", values, "mpc", 5.0, delayed)
    assert blind.metrics["cross_track_max_m"] > 0.5
    assert compensated.metrics["cross_track_max_m"] < 0.005


def test_mpc_copes_with_steering_lag_rate_limit_speed_error_and_heading_noise():
    options = PlantOptions(gps_noise_std=0.02, heading_noise_std=0.005, actuation_delay=0.1,
                           steering_time_constant=0.1, steering_rate_limit=0.5,
                           speed_scale=1.05, seed=2)
    for name in ("lane_change", "circle"):
        metrics = run_track(name, resolve(), "mpc", 3.0, options).metrics
        assert metrics["cross_track_rms_m"] < 0.03 and metrics["goal_reached"], metrics


def test_plant_steering_rate_limit_slows_the_wheels():
    from mpc_tracker.control.model import VehicleGeometry

    plant = Plant(VehicleGeometry(), np.zeros(3), PlantOptions(steering_rate_limit=0.2))
    plant.command(np.array([1.0, 0.5]))
    applied = plant.advance(1.0)
    assert applied[1] == pytest.approx(0.2)


def test_csv_tracks_load_with_speeds_and_bad_files_are_path_errors(tmp_path):
    good = tmp_path / "row.csv"
    x = np.arange(0.0, 30.01, 0.5)
    good.write_text("x,y,speed\n" + "".join(f"{v},{0.0},{1.5}\n" for v in x))
    run = run_track(f"file:{good}", resolve(), "mpc", 3.0)
    assert run.metrics["goal_reached"]
    assert run.metrics["top_speed_m_s"] < 1.55  # the file's speed column caps the profile
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n0,0\n1,oops\n")
    with pytest.raises(PathError, match=r"bad.csv:3: expected numbers"):
        track(f"file:{bad}")
    with pytest.raises(PathError, match="cannot read path file"):
        track(f"file:{tmp_path / 'absent.csv'}")
    with pytest.raises(PathError, match="unknown track"):
        track("oval")
