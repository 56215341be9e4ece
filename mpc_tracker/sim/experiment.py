# SPDX-License-Identifier: Apache-2.0
"""Offline runs of named scenarios: build the tracker and plant, simulate, evaluate.

The study's runs track a time-indexed reference robot; tracks are geometric paths followed
by the MPC or a baseline, evaluated by the distance of the true antenna point to the path.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.analysis.metrics import path_metrics, tracking_metrics
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import PathError, PathReference, Reference, path_reference
from mpc_tracker.control.speed_profile import travel_time
from mpc_tracker.control.tracking_step import MpcTracker, TrackingStep
from mpc_tracker.params import resolve
from mpc_tracker.sim.baselines import BASELINES
from mpc_tracker.sim.plants import plant_from_values, plant_options_from
from mpc_tracker.sim.scenarios import STUDY_RUNS, track
from mpc_tracker.sim.simulation import PlantOptions, SimulationLog, run_closed_loop


@dataclass(frozen=True)
class OfflineRun:
    """A finished run with what is needed to report and plot it."""

    scenario: str
    settings: MpcSettings
    log: SimulationLog
    reference: Reference
    reference_states: np.ndarray  # (K, 3) reference at the logged times
    metrics: dict[str, Any]
    delay_compensation: float = 0.0  # s, what the tracker compensated
    measurement_filter_time: float = 0.0  # s, the tracker's GPS filter time constant


def geometry_from(values: Mapping[str, Any]) -> VehicleGeometry:
    """Vehicle geometry from schema values."""
    return VehicleGeometry.from_parameters(values)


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
    """One of the study's runs: track its reference robot from its initial state.

    The tracker compensates ``delay_compensation`` and filters with
    ``measurement_filter_time`` as the values say; the plant is the one they name
    (``plant_model``, ``vehicle``), with ``plant_options`` or the values' ``plant_*``.
    """
    run = STUDY_RUNS[scenario]
    settings = MpcSettings.from_parameters(values)
    reference = run.reference(settings.geometry)
    delay = float(values["delay_compensation"])
    filter_time = float(values["measurement_filter_time"])
    tracker = MpcTracker(settings, reference, delay_compensation=delay,
                         measurement_filter_time=filter_time,
                         use_measured_twist=values["use_measured_twist"])
    # The reference robot is already moving at t = 0; so is the robot (rate limits start there).
    tracker.start_from(np.array(run.reference_input))
    plant = plant_from_values(values, settings.geometry, np.array(run.initial_state),
                              plant_options, initial_steering=run.reference_input[1],
                              initial_speed=run.reference_input[0])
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
        log.plan_violations,
    )
    return OfflineRun(scenario, settings, log, reference, reference_states, metrics, delay,
                      filter_time)


CONTROLLERS = ("mpc", "pure_pursuit", "stanley")
SPEED_LIMIT_MARGIN = 1.2  # a run at path speed V needs a vehicle that can go a bit faster


@dataclass(frozen=True)
class TrackRun:
    """A finished run along a path."""

    track: str
    controller: str
    speed: float  # requested path speed (m/s)
    values: dict[str, Any]  # the parameters the run used
    log: SimulationLog
    reference: PathReference
    metrics: dict[str, Any]
    waypoints: np.ndarray  # (K, 2) the track as given (the reference may end before it)
    delay_compensation: float | None = None  # s the MPC was told (None: a baseline)

    @property
    def cross_track_errors(self) -> np.ndarray:
        """Distance (m) of the true antenna point to the path, one per logged step."""
        return self.reference.cross_track_distance(self.log.array("states")[:, :2])


def track_values(values: Mapping[str, Any], speed: float | None = None) -> dict[str, Any]:
    """Parameters for a track run at path ``speed``; ``speed_limit`` raised to 1.2 x speed.

    Raises:
        ParameterError: the speed is out of the schema's range.
    """
    merged = dict(values)
    if speed is not None:
        merged["path_speed"] = speed
        merged["speed_limit"] = max(float(merged["speed_limit"]), SPEED_LIMIT_MARGIN * speed)
    return resolve(merged)


def run_track(
    track_name: str,
    values: Mapping[str, Any],
    controller: str = "mpc",
    speed: float | None = None,
    plant_options: PlantOptions | None = None,
    duration: float | None = None,
    compensate_delay: bool = True,
    baseline_gains: Mapping[str, float] | None = None,
    record_twist: bool = False,
) -> TrackRun:
    """Drive a standard track (or ``file:PATH.csv``) from its start, at rest, on the path.

    Open paths run until the goal is reached (or twice the nominal time plus 30 s); closed
    paths for one lap. With ``compensate_delay`` the MPC knows the plant's actuation delay.
    ``baseline_gains`` are keyword arguments of a baseline (its tuned gains). With
    ``record_twist`` the sensors' twist is logged every step (``log.twists``) even when the
    controller does not take it, e.g. for a bag whose odometry carries it.
    The plant is the one the values name (``plant_model``, ``vehicle``); its options are
    ``plant_options``, or the values' ``plant_*``.

    Raises:
        PathError: unknown track, unreadable or unusable path file.
        ValueError: unknown controller, or a plant that does not fit the geometry.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"controller {controller!r} is not one of {', '.join(CONTROLLERS)}")
    values = track_values(values, speed)
    options = plant_options or plant_options_from(values)
    path = track(track_name)
    reference = path_reference(path.poses, None, values, path.speeds)
    if not isinstance(reference, PathReference):
        raise PathError(f"track {track_name!r} is timed; tracks must be geometric paths")
    settings = MpcSettings.from_parameters(values)
    start_state = np.array([*reference.path.xy[0], reference.heading.heading[0]])
    start_steering = float(reference.horizon(0.0, start_state, 1, settings.step_time)
                           .inputs[0, 1])
    delay = None
    if controller == "mpc":
        delay = options.actuation_delay if compensate_delay else values["delay_compensation"]
        tracker = MpcTracker(settings, reference, delay_compensation=delay,
                             measurement_filter_time=values["measurement_filter_time"],
                             use_measured_twist=values["use_measured_twist"])
    else:
        tracker = BASELINES[controller](settings, reference, **(baseline_gains or {}))
    tracker.start_from(np.array([0.0, start_steering]))
    plant = plant_from_values(values, settings.geometry, start_state, options,
                              initial_steering=start_steering)
    nominal = float(travel_time(reference.path.s, reference.speed)[-1])
    nominal += float(np.max(reference.speed)) / values["path_acceleration_limit"]
    limit = duration if duration is not None else 2.0 * nominal + 30.0
    length = reference.path.length

    first_progress: list[float] = []

    def lapped(step: TrackingStep) -> bool:
        if step.reference is None or not np.isfinite(step.reference.progress_m):
            return False
        if not first_progress:
            first_progress.append(step.reference.progress_m)
        return step.reference.progress_m >= first_progress[0] + length

    def finished(step: TrackingStep) -> bool:
        if reference.closed:
            return lapped(step)
        stopped_for_good = bool(reference.end_warning) and step.message == reference.end_warning
        return step.status == "goal_reached" or stopped_for_good

    log = run_closed_loop(tracker, plant, limit, until=None if duration else finished,
                          record_twist=record_twist)
    goal = any(step.status == "goal_reached" for step in log.steps)
    if reference.closed:
        first_progress.clear()
        goal = any([lapped(step) for step in log.steps])
    errors = reference.cross_track_distance(log.array("states")[:, :2])
    compute_times = np.array(
        [step.mpc.compute_time_s for step in log.steps if step.mpc is not None]
    )
    metrics = path_metrics(errors, log.array("commands"), settings.input_lower,
                           settings.input_upper, goal, solver_failure_count(log), compute_times,
                           log.plan_violations)
    metrics.update({
        "track": track_name,
        "controller": controller,
        "speed": float(values["path_speed"]),
        "top_speed_m_s": float(np.max(log.array("applied")[:, 0])),
        "duration_s": float(log.times[-1] + settings.step_time),
        "path_length_m": length,
        "closed": bool(reference.closed),
    })
    return TrackRun(track_name, controller, float(values["path_speed"]), values, log,
                    reference, metrics, path.poses[:, :2].copy(),
                    None if delay is None else float(delay))
