# SPDX-License-Identifier: Apache-2.0
"""Offline runs of named scenarios: build the tracker and plant, simulate, evaluate."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.metrics import tracking_metrics
from mpc_tracker.model import VehicleGeometry
from mpc_tracker.mpc import MpcSettings
from mpc_tracker.reference import Reference
from mpc_tracker.scenarios import STUDY_RUNS
from mpc_tracker.simulation import Plant, PlantOptions, SimulationLog, run_closed_loop
from mpc_tracker.tracker import MpcTracker


@dataclass(frozen=True)
class OfflineRun:
    """A finished run with what is needed to report and plot it."""

    scenario: str
    settings: MpcSettings
    log: SimulationLog
    reference: Reference
    reference_states: np.ndarray  # (K, 3) reference at the logged times
    metrics: dict[str, Any]


def geometry_from(values: Mapping[str, Any]) -> VehicleGeometry:
    """Vehicle geometry from schema values."""
    return VehicleGeometry(
        values["wheelbase"], values["gps_offset_forward"], values["gps_offset_left"]
    )


def solver_failure_count(log: SimulationLog) -> int:
    """Steps whose command did not come from a solved QP."""
    return sum(
        1 for step in log.steps if step.mpc is not None and step.mpc.status.is_fallback
    )


def run_study(
    scenario: str,
    values: Mapping[str, Any],
    duration: float | None = None,
    plant_options: PlantOptions | None = None,
) -> OfflineRun:
    """One of the study's runs: track its reference robot from its initial state."""
    run = STUDY_RUNS[scenario]
    settings = MpcSettings.from_parameters(values)
    reference = run.reference(settings.geometry)
    tracker = MpcTracker(settings, reference)
    # The reference robot is already moving at t = 0; so is the robot (rate limits start there).
    tracker.start_from(np.array(run.reference_input))
    plant = Plant(
        settings.geometry,
        np.array(run.initial_state),
        plant_options or PlantOptions(),
        initial_steering=run.reference_input[1],
    )
    log = run_closed_loop(tracker, plant, run.duration if duration is None else duration)
    times = log.array("times")
    reference_states = reference.state_at(times)
    compute_times = np.array(
        [step.mpc.compute_time_s for step in log.steps if step.mpc is not None]
    )
    metrics = tracking_metrics(
        times,
        log.array("states"),
        reference_states,
        log.array("commands"),
        settings.input_lower,
        settings.input_upper,
        solver_failure_count(log),
        compute_times,
    )
    return OfflineRun(scenario, settings, log, reference, reference_states, metrics)


