# SPDX-License-Identifier: Apache-2.0
"""The study's three runs, closed loop, offline: reproduced, and fixed."""

import json
from pathlib import Path

import numpy as np
import pytest

from mpc_tracker.params import load_parameter_file, resolve
from mpc_tracker.sim.experiment import run_study

CONFIG = Path(__file__).resolve().parent.parent / "config"


def values(config: str = "params.yaml", **overrides):
    merged = load_parameter_file(CONFIG / config, "controller")
    merged.update(overrides)
    return resolve(merged)


def position_errors(run) -> np.ndarray:
    return np.hypot(*(run.log.array("states")[:, :2] - run.reference_states[:, :2]).T)


def error_after(run, seconds: float) -> float:
    times = run.log.array("times")
    return float(position_errors(run)[times >= seconds].max())


@pytest.mark.parametrize("scenario", ["study1", "study2"])
@pytest.mark.parametrize("config", ["params.yaml", "study.yaml"])
def test_robot_starting_on_the_reference_stays_on_it(scenario, config):
    run = run_study(scenario, values(config))
    assert run.metrics["position_error_max_m"] < 1e-4
    assert run.metrics["constraint_violations"] == 0
    assert run.metrics["solver_failures"] == 0


def test_run3_with_tuned_parameters_converges_fast():
    run = run_study("study3", values())
    assert run.metrics["position_error_max_m"] == pytest.approx(np.sqrt(2.0))
    assert error_after(run, 15.0) < 0.05
    assert error_after(run, 30.0) < 0.005
    assert run.metrics["constraint_violations"] == 0
    assert run.metrics["solver_failures"] == 0


def test_run3_with_the_study_weights_and_exact_model_still_converges():
    run = run_study("study3", values("study.yaml"))
    assert run.metrics["position_error_final_m"] < 0.01
    assert run.metrics["constraint_violations"] == 0


def test_the_study_literal_model_runs_and_stays_within_limits():
    run = run_study("study3", values("study.yaml", model="study"))
    assert run.metrics["constraint_violations"] == 0
    assert np.isfinite(run.metrics["position_error_final_m"])


@pytest.mark.parametrize(
    "geometry",
    [
        {"gps_offset_forward": 2.0, "gps_offset_left": 0.5},
        {"gps_offset_forward": 0.0, "gps_offset_left": 0.0, "wheelbase": 1.2},
        {"gps_offset_forward": 1.0, "gps_offset_left": -0.4, "wheelbase": 4.0},
    ],
)
def test_other_antenna_positions_and_wheelbases_converge(geometry):
    run = run_study("study3", values(**geometry))
    assert error_after(run, 40.0) < 0.01
    assert run.metrics["constraint_violations"] == 0
    assert run.metrics["solver_failures"] == 0


@pytest.mark.parametrize("heading", [5.0, -20.0, 100.0])
def test_large_headings_are_compared_modulo_two_pi(heading, monkeypatch):
    from mpc_tracker.sim import scenarios

    base = scenarios.STUDY_RUNS["study3"]
    shifted = scenarios.StudyRun((-1.0, -1.0, heading), base.reference_input,
                                 (0.0, 0.0, heading + 2 * np.pi * 3))
    monkeypatch.setitem(scenarios.STUDY_RUNS, "study3", shifted)
    run = run_study("study3", values())
    assert error_after(run, 30.0) < 0.005
    assert run.metrics["heading_error_final_rad"] < 1e-3


def test_study_runs_use_the_delay_compensation_and_filter_of_their_values():
    from mpc_tracker.bag.run_bag import PARAMETERS_KEY
    from mpc_tracker.sim.offline_bag import offline_recording
    from mpc_tracker.sim.simulation import PlantOptions

    delayed = PlantOptions(actuation_delay=0.2)
    raw = run_study("study3", values(measurement_filter_time=0.0), 20.0, delayed)
    compensated = run_study("study3", values(delay_compensation=0.2,
                                             measurement_filter_time=0.0), 20.0, delayed)
    filtered = run_study("study3", values(measurement_filter_time=1.0), 20.0, delayed)
    assert (compensated.delay_compensation, compensated.measurement_filter_time) == (0.2, 0.0)
    assert filtered.measurement_filter_time == 1.0
    commands = {name: run.log.array("commands") for name, run in
                (("raw", raw), ("compensated", compensated), ("filtered", filtered))}
    assert not np.allclose(commands["raw"], commands["compensated"])
    assert not np.allclose(commands["raw"], commands["filtered"])
    # The run's bag records the values the tracker used.
    _, custom = offline_recording(compensated, values(delay_compensation=0.2,
                                                      measurement_filter_time=0.0), delayed)
    recorded = json.loads(custom[PARAMETERS_KEY])
    assert (recorded["delay_compensation"], recorded["measurement_filter_time"]) == (0.2, 0.0)
