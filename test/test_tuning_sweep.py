# SPDX-License-Identifier: Apache-2.0
"""The estimator sweep (``python -m mpc_tracker.sim.tuning --mpc``) that chose the MPC's
settings in config/vehicle_N.yaml: every candidate of its grid runs every row on the
vehicle's plant at the seed given, with its own settings, and its score is its rows' mean.
"""

from __future__ import annotations

import json

import pytest

from mpc_tracker.params import resolve
from mpc_tracker.sim import tuning
from mpc_tracker.sim.experiment import run_track
from mpc_tracker.sim.plants import plant_options_from

GRID = {"disturbance_time_constant": (0.5, 4.0), "measurement_filter_time": (0.6,)}


def row_rms(settings: dict, track: str, speed: float, seed: int) -> float:
    """The row run on its own, as the sweep's arguments say (vehicle 2, ST, 2 cm, 0.1 s)."""
    values = resolve({**tuning.sweep_values(2, "st", 4.0), **settings})
    options = plant_options_from(values, gps_noise_std=0.02, actuation_delay=0.1, seed=seed)
    return run_track(track, values, "mpc", speed, options).metrics["cross_track_rms_m"]


def test_the_mpc_sweep_runs_every_candidate_with_its_settings_at_its_seed(tmp_path,
                                                                          monkeypatch):
    monkeypatch.setattr(tuning, "MPC_GRID", GRID)
    assert tuning.main(["--mpc", "--vehicles", "2", "--seed", "1", "--out", str(tmp_path)]) == 0
    sweep = json.loads((tmp_path / "mpc_sweep.json").read_text())
    assert [entry["settings"] for entry in sweep] == [
        {"disturbance_time_constant": 0.5, "measurement_filter_time": 0.6},
        {"disturbance_time_constant": 4.0, "measurement_filter_time": 0.6}]
    assert all(entry["vehicle"] == "2" and entry["seed"] == 1 for entry in sweep)
    for entry in sweep:
        runs = entry["runs"]
        assert [(run["track"], run["speed"]) for run in runs] == list(tuning.MPC_ROWS)
        assert all(run["goal_reached"] for run in runs)
        assert entry["mean_rms_m"] == pytest.approx(
            sum(run["cross_track_rms_m"] for run in runs) / len(runs))
    # The settings and the seed reach the runs: another time constant, another error; the
    # first row run on its own gives the sweep's number, and another seed does not.
    first = [entry["runs"][0]["cross_track_rms_m"] for entry in sweep]
    assert first[0] != first[1]
    track, speed = tuning.MPC_ROWS[0]
    assert row_rms(sweep[1]["settings"], track, speed, seed=1) == first[1]
    assert row_rms(sweep[1]["settings"], track, speed, seed=2) != first[1]
