# SPDX-License-Identifier: Apache-2.0
"""Surveyed tracks: the standard shapes as a GPS survey records them.

A survey walks the true path and logs a fix every 0.1 to 1.5 m, each jittered by the
receiver's noise, sometimes logging the same fix twice. Following such waypoints well means
following the true path, so the run is scored against the true path, not the waypoints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.path_search import distance_to_polyline
from mpc_tracker.control.reference import PathError, PathReference, path_reference
from mpc_tracker.sim.scenarios import (
    circle_track,
    figure_eight_track,
    lane_change_track,
    s_curve_track,
)

SHAPES = {
    "circle": (circle_track, True),
    "s_curve": (s_curve_track, False),
    "figure_eight": (figure_eight_track, True),
    "lane_change": (lane_change_track, False),
}


@dataclass(frozen=True)
class Survey:
    """Surveyed waypoints of a shape and the true path they were taken from."""

    shape: str
    seed: int
    poses: np.ndarray  # (K, 3) [x (m), y (m), yaw NaN] as surveyed
    truth: np.ndarray  # (M, 2) the true path, densely (1 cm)
    noise: float  # m, jitter per coordinate


def survey(
    shape: str,
    seed: int = 0,
    noise: float = 0.05,
    spacing: tuple[float, float] = (0.1, 1.5),
    duplicates: float = 0.1,
) -> Survey:
    """Waypoints of ``shape`` logged every U(spacing) m, jittered N(0, noise), with repeats.

    ``duplicates`` is the share of fixes logged twice (the same jittered position).
    """
    builder, closed = SHAPES[shape]
    truth = builder(spacing=0.01)[:, :2]
    if closed:
        truth = np.vstack((truth, truth[:1]))
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(truth, axis=0).T))))
    rng = np.random.default_rng(seed)
    steps = rng.uniform(*spacing, size=int(arc[-1] / spacing[0]) + 2)
    at = np.concatenate(([0.0], np.cumsum(steps)))
    at = at[at < arc[-1] - (spacing[0] if closed else 0.0)]
    if not closed:
        at = np.append(at, arc[-1])
    points = np.stack((np.interp(at, arc, truth[:, 0]), np.interp(at, arc, truth[:, 1])), axis=1)
    points += rng.normal(0.0, noise, points.shape)
    repeat = np.nonzero(rng.random(len(points)) < duplicates)[0]
    points = np.insert(points, repeat, points[repeat], axis=0)
    poses = np.column_stack((points, np.full(len(points), np.nan)))
    return Survey(shape, seed, poses, truth, noise)


def follow_survey(
    surveyed: Survey,
    values: dict[str, Any] | None = None,
    speed: float = 2.0,
    duration: float | None = None,
) -> dict[str, Any]:
    """Drive the surveyed waypoints offline with the MPC; errors to the true path (m).

    Returns the cross-track RMS and maximum to the true path, whether the run finished (goal
    or one lap), and the reference's notes.
    """
    from mpc_tracker.control.mpc import MpcSettings
    from mpc_tracker.control.speed_profile import travel_time
    from mpc_tracker.control.tracking_step import MpcTracker
    from mpc_tracker.params import resolve
    from mpc_tracker.sim.experiment import track_values
    from mpc_tracker.sim.simulation import Plant, PlantOptions, run_closed_loop

    values = track_values(resolve(values or {}), speed)
    reference = path_reference(surveyed.poses, None, values)
    if not isinstance(reference, PathReference):
        raise PathError("a survey must give a geometric path")
    settings = MpcSettings.from_parameters(values)
    start_state = np.array([*reference.path.xy[0], reference.heading.heading[0]])
    start_steering = float(reference.horizon(0.0, start_state, 1, settings.step_time)
                           .inputs[0, 1])
    tracker = MpcTracker(settings, reference,
                         measurement_filter_time=values["measurement_filter_time"],
                         use_measured_twist=values["use_measured_twist"])
    tracker.start_from(np.array([0.0, start_steering]))
    plant = Plant(settings.geometry, start_state, PlantOptions(), initial_steering=start_steering)
    nominal = float(travel_time(reference.path.s, reference.speed)[-1]) + speed + 10.0
    length = reference.path.length
    first: list[float] = []

    def finished(step: Any) -> bool:
        if step.status == "goal_reached":
            return True
        if not reference.closed or step.reference is None:
            return False
        progress = step.reference.progress_m
        if not math.isfinite(progress):
            return False
        if not first:
            first.append(progress)
        return progress >= first[0] + length

    log = run_closed_loop(tracker, plant, duration if duration is not None else nominal,
                          until=finished)
    positions = log.array("states")[:, :2]
    errors = distance_to_polyline(surveyed.truth, positions)
    done = any(finished(step) for step in log.steps[-1:])
    return {
        "shape": surveyed.shape,
        "seed": surveyed.seed,
        "cross_track_rms_m": float(np.sqrt(np.mean(errors**2))),
        "cross_track_max_m": float(np.max(errors)),
        "finished": bool(done),
        "poses": len(surveyed.poses),
        "estimated_noise_m": reference.path.noise,
        "notes": reference.notes,
    }
