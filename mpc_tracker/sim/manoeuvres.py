# SPDX-License-Identifier: Apache-2.0
"""Paths with cusps built from the vehicle's own motion, and offline runs along them.

A manoeuvre is a list of moves, each a constant input [v, alpha] held for a distance: the
antenna path is what the vehicle's antenna traces driving them (the model's exact arcs), so
every path is drivable by construction and its cusps are where the speed changes sign. The
poses carry the vehicle heading (Smac Hybrid-A*'s convention: a reverse segment's poses
face against the travel) or, ``orientations=False``, the identity on all but the last pose
(NavFn's: no orientation, the geometry tells the cusps).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.model import VehicleGeometry, constant_input_trajectory
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import PathError, path_reference
from mpc_tracker.control.reversing import SegmentedReference
from mpc_tracker.control.tracking_step import MpcTracker, TrackingStep
from mpc_tracker.params import resolve
from mpc_tracker.sim.baselines import BASELINES
from mpc_tracker.sim.plants import plant_from_values
from mpc_tracker.sim.simulation import SimulationLog, run_closed_loop

__all__ = ["MANOEUVRES", "Move", "ManoeuvreRun", "manoeuvre_poses", "run_manoeuvre"]


@dataclass(frozen=True)
class Move:
    """Drive ``distance`` m (rear axle) at steering ``steering`` (rad); ``direction`` +1/-1."""

    distance: float
    steering: float
    direction: int = 1


STEERING_RAMP_M = 1.5  # m of rear-axle travel over which the steering changes (one direction)

# Each: a list of moves from the origin heading +x. Steering 0.35 rad: a 6.7 m rear-axle
# radius on the 2.5 m wheelbase (the limit is 0.52 rad), so the MPC has room to correct.
MANOEUVRES: dict[str, tuple[Move, ...]] = {
    # Forward left arc, reverse arc steered right (the heading turns on), forward left arc
    # and out: a 180 degree turn in about 15 m of road.
    "three_point_turn": (Move(7.0, 0.35), Move(7.0, -0.35, -1), Move(7.0, 0.35),
                         Move(4.0, 0.0)),
    # Backwards along a straight line.
    "straight_reverse": (Move(10.0, 0.0, -1),),
    # A short run forward, then a long reverse S (left, then right, backwards).
    "reverse_s": (Move(4.0, 0.0), Move(9.0, 0.3, -1), Move(9.0, -0.3, -1)),
    # Forward, then back over the same line and beyond.
    "forward_then_reverse": (Move(6.0, 0.0), Move(10.0, 0.0, -1)),
}


def manoeuvre_poses(moves: Sequence[Move], geometry: VehicleGeometry, heading: float = 0.0,
                    spacing: float = 0.05, orientations: bool = True) -> np.ndarray:
    """Antenna poses ``(K, 3)`` [x, y, yaw] of the vehicle driving ``moves`` from the origin.

    The vehicle starts with its rear axle at the origin and heading ``heading`` (rad); poses
    every ``spacing`` m of rear-axle travel. Without ``orientations`` every yaw but the last
    is 0 (a grid planner's identity quaternions).
    """
    start = np.array([geometry.gps_offset_forward * math.cos(heading)
                      - geometry.gps_offset_left * math.sin(heading),
                      geometry.gps_offset_forward * math.sin(heading)
                      + geometry.gps_offset_left * math.cos(heading), heading])
    pieces = [start[None, :]]
    state, steering, direction = start, 0.0, 0
    for move in moves:
        count = max(int(math.ceil(move.distance / spacing)), 1)
        step = move.distance / count
        # Within one direction the steering turns over STEERING_RAMP_M (a step of it would
        # kink the antenna path); at a cusp it turns at rest.
        begin = steering if move.direction == direction else move.steering
        for k in range(count):
            share = min((k + 0.5) * step / STEERING_RAMP_M, 1.0)
            control = np.array([move.direction, begin + share * (move.steering - begin)])
            state = constant_input_trajectory(state, control, np.array([step]), geometry)[0]
            pieces.append(state[None, :])
        steering, direction = move.steering, move.direction
    poses = np.vstack(pieces)
    if not orientations:
        poses[:-1, 2] = 0.0
    return poses


@dataclass(frozen=True)
class ManoeuvreRun:
    """A finished offline run along a path with cusps."""

    poses: np.ndarray  # (K, 3) the path given
    reference: SegmentedReference
    log: SimulationLog
    metrics: dict[str, Any]


def _segment_of(step: TrackingStep) -> int:
    return -1 if step.reference is None else int(step.reference.progress.segment)


def run_manoeuvre(poses: np.ndarray, values: Mapping[str, Any], duration: float = 120.0,
                  controller: str = "mpc", gains: Mapping[str, float] | None = None
                  ) -> ManoeuvreRun:
    """Drive the path of ``poses`` from rest at its start, until the goal.

    ``controller``: the MPC, or a baseline of :data:`~mpc_tracker.sim.baselines.BASELINES`
    with keyword ``gains``.

    ``values`` are schema overrides (``allow_reversing`` is set); the plant is the one they
    name. Metrics per direction segment: RMS and max distance of the true antenna point to
    that segment while it was tracked, the commanded speeds' signs; per cusp the distance of
    the antenna from the cusp when the next segment began; at the end the goal errors.

    Raises:
        PathError: the path is refused (the message says why), or has no cusp and no
            reverse segment.
    """
    values = resolve({**values, "allow_reversing": True})
    reference = path_reference(poses, None, values)
    if not isinstance(reference, SegmentedReference):
        raise PathError("the path has no cusp and no reverse segment")
    settings = MpcSettings.from_parameters(values)
    first = reference.segments[0]
    start = first.states_along(np.array([0.0]))[0]
    if controller == "mpc":
        tracker: Any = MpcTracker(settings, reference,
                                  delay_compensation=values["delay_compensation"],
                                  measurement_filter_time=values["measurement_filter_time"],
                                  use_measured_twist=values["use_measured_twist"])
    elif controller in BASELINES:
        tracker = BASELINES[controller](settings, reference, **(gains or {}))
    else:
        raise ValueError(f"controller {controller!r} is not mpc or one of "
                         f"{', '.join(BASELINES)}")
    steering = float(reference.horizon(0.0, start, 1, settings.step_time).inputs[0, 1])
    tracker.start_from(np.array([0.0, steering]))
    plant = plant_from_values(values, settings.geometry, start, initial_steering=steering)

    def finished(step: TrackingStep) -> bool:
        return step.status == "goal_reached" or step.status == "reference_warning"

    log = run_closed_loop(tracker, plant, duration, until=finished)
    return ManoeuvreRun(np.asarray(poses, dtype=float), reference, log,
                        manoeuvre_metrics(reference, log))


def manoeuvre_metrics(reference: SegmentedReference, log: SimulationLog) -> dict[str, Any]:
    """Per segment and cusp numbers of a run (see :func:`run_manoeuvre`)."""
    states = log.array("states")
    commands = log.array("commands")
    segment = np.array([_segment_of(step) for step in log.steps])
    rows = []
    for index, direction in enumerate(reference.directions):
        mask = segment == index
        errors = (reference.segment_distance(index, states[mask, :2]) if np.any(mask)
                  else np.zeros(0))
        speeds = commands[mask, 0]
        rows.append({
            "segment": index,
            "direction": direction,
            "steps": int(np.count_nonzero(mask)),
            "rms_m": float(np.sqrt(np.mean(errors**2))) if errors.size else math.nan,
            "max_m": float(np.max(errors)) if errors.size else math.nan,
            "wrong_sign_commands": int(np.count_nonzero(direction * speeds < -1e-9)),
        })
    cusps = []
    for index in range(len(reference.segments) - 1):
        switched = np.flatnonzero(segment == index + 1)
        end = reference.segments[index].states_along(
            np.array([reference.lengths[index]]))[0, :2]
        if switched.size == 0:
            cusps.append(math.nan)
            continue
        cusps.append(float(np.hypot(*(states[switched[0], :2] - end))))
    last = reference.segments[-1]
    goal = last.states_along(np.array([reference.lengths[-1]]))[0]
    heading_error = (states[-1, 2] - goal[2] + math.pi) % (2.0 * math.pi) - math.pi
    return {
        "segments": rows,
        "cusp_stop_distance_m": cusps,
        "goal_reached": any(step.status == "goal_reached" for step in log.steps),
        "goal_position_error_m": float(np.hypot(*(states[-1, :2] - goal[:2]))),
        "goal_heading_error_rad": float(abs(heading_error)),
        "duration_s": float(log.times[-1]) if log.times else 0.0,
    }
