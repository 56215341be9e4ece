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

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.analysis.metrics import goal_errors, segmented_path_metrics
from mpc_tracker.control.goal_checks import GoalChecker
from mpc_tracker.control.model import VehicleGeometry, constant_input_trajectory
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import PathError, path_reference
from mpc_tracker.control.reversing import SegmentedReference
from mpc_tracker.control.tracking_step import MpcTracker, TrackingStep
from mpc_tracker.params import resolve
from mpc_tracker.sim.baselines import BASELINES
from mpc_tracker.sim.experiment import solver_failure_count
from mpc_tracker.sim.plants import plant_from_values
from mpc_tracker.sim.simulation import SimulationLog, run_closed_loop

__all__ = ["MANOEUVRES", "MANOEUVRE_SCENARIOS", "Move", "ManoeuvreRun", "manoeuvre_poses",
           "road_three_point_turn", "run_manoeuvre", "scenario_poses"]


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


# A three-point turn on a two-lane road (m): 7 m between the kerbs (two 3.5 m lanes, as a
# residential street), its tyres kept 0.25 m off each kerb; it drives out 4 m at the end.
ROAD_WIDTH_M = 7.0
KERB_MARGIN_M = 0.25
TURN_EXIT_M = 4.0
_ANGLE_STEP = 1e-4  # rad: the resolution the legs' ends are found at


def road_three_point_turn(values: Mapping[str, Any], road_width: float = ROAD_WIDTH_M,
                          margin: float = KERB_MARGIN_M) -> tuple[Move, ...]:
    """The three-point turn a driver makes across a road, at the car's tightest turn.

    Every arc is at the minimum turning radius ``R = wheelbase / tan(steering_limit)``
    (4.33 m for the defaults); the steering turns at rest at each cusp. Starting beside the
    right kerb (its side ``margin`` off it) heading along the road: forward at full left
    lock until a tyre comes within ``margin`` of the far kerb, reverse at full right lock
    until one comes within ``margin`` of the near kerb, forward at full left lock until,
    with the steering straightened over STEERING_RAMP_M, the car faces back down the road,
    and out TURN_EXIT_M. The tyres bound it (wheels at the axles' ends, ``vehicle_width``
    apart): a kerb stops the wheels while the bumpers pass over it, as in any driver's
    turn. (With its bumpers inside the margins too, the default 4.3 m car needs 7.17 m.)

    Raises:
        PathError: the road is too narrow for three points (a tyre would cross a kerb), or
            so wide for the turning radius that the car turns round in one forward arc.
    """
    values = resolve(dict(values))
    wheelbase, limit = float(values["wheelbase"]), float(values["steering_limit"])
    radius = wheelbase / math.tan(limit)
    half = 0.5 * float(values["vehicle_width"])
    wheels = np.array([[0.0, half], [0.0, -half], [wheelbase, half], [wheelbase, -half]])
    near = -(margin + half)  # the kerbs' y in the start's rear-axle frame
    far = near + road_width

    def tyre_y(rear_y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        return (rear_y[:, None] + np.outer(np.sin(heading), wheels[:, 0])
                + np.outer(np.cos(heading), wheels[:, 1]))

    def first(reached: np.ndarray) -> int:
        hits = np.flatnonzero(reached)
        if hits.size == 0 or hits[0] == 0:
            raise PathError(f"a {road_width:g} m road is too narrow for a three-point turn "
                            f"at a {radius:.2f} m turning radius")
        return int(hits[0]) - 1

    turn = np.arange(0.0, math.pi, _ANGLE_STEP)
    # Forward, left lock: the rear axle on the circle about (0, R).
    reach = tyre_y(radius * (1.0 - np.cos(turn)), turn).max(axis=1)
    if reach.max() <= far - margin:
        raise PathError(f"a car with a {radius:.2f} m turning radius turns round on a "
                        f"{road_width:g} m road in one forward arc (its tyres come no nearer "
                        f"than {far - reach.max():.2f} m to the far kerb): no three-point turn")
    out = first(reach > far - margin)
    heading_1 = turn[out]
    rear_1_y = radius * (1.0 - math.cos(heading_1))
    # Reverse, right lock: about the centre R to the car's right, the heading turning on.
    centre_y = rear_1_y - radius * math.cos(heading_1)
    heading = heading_1 + turn
    back = first(tyre_y(centre_y + radius * np.cos(heading), heading).min(axis=1)
                 < near + margin)
    heading_2 = heading[back]
    # Forward, left lock, to the heading from which straightening the wheels ends at pi.
    ramp = manoeuvre_poses((Move(STEERING_RAMP_M, limit), Move(STEERING_RAMP_M, 0.0)),
                           VehicleGeometry(wheelbase, 0.0, 0.0))
    straightening = float(ramp[-1, 2]) - STEERING_RAMP_M / radius
    arc_3 = radius * (math.pi - straightening - heading_2)
    moves = (Move(float(radius * heading_1), limit),
             Move(float(radius * (heading_2 - heading_1)), -limit, -1),
             Move(float(arc_3), limit), Move(TURN_EXIT_M, 0.0))
    rear = manoeuvre_poses(moves, VehicleGeometry(wheelbase, 0.0, 0.0))
    tyres = tyre_y(rear[:, 1], rear[:, 2])
    if tyres.max() > far or tyres.min() < near:
        raise PathError(f"a {road_width:g} m road is too narrow for a three-point turn at a "
                        f"{radius:.2f} m turning radius: a tyre crosses a kerb on the last leg")
    return moves


def three_point_turn_poses(values: Mapping[str, Any]) -> np.ndarray:
    """Antenna poses of :func:`road_three_point_turn` for ``values``' car, from the origin."""
    return manoeuvre_poses(road_three_point_turn(values), VehicleGeometry.from_parameters(values))


def parking_scenario_poses(values: Mapping[str, Any], scenario: str) -> np.ndarray:
    """Antenna poses of a parking ``scenario`` OMPL's curves plan (sim/parking.py).

    Into the gap SCENARIO_GAPS gives it (parallel_parking 2.25, tight_parking 1.5 car lengths).
    """
    from mpc_tracker.sim.parking import SCENARIO_GAPS, parking_poses  # builds on this module

    return parking_poses(values, SCENARIO_GAPS[scenario])


# Scenarios of ``mpc-tracker simulate`` and ``run``: a manoeuvre's antenna poses for the run's
# parameters (Smac-style headings). ``parking`` is the tight gap: parallel parking into 1.5 car
# lengths, the name the issue asked for (``--scenario parking``).
MANOEUVRE_SCENARIOS = {
    "three_point_turn": three_point_turn_poses,
    **{name: functools.partial(parking_scenario_poses, scenario=name)
       for name in ("parallel_parking", "tight_parking")},
    "parking": functools.partial(parking_scenario_poses, scenario="tight_parking"),
}


def scenario_poses(name: str, values: Mapping[str, Any]) -> np.ndarray:
    """Antenna poses ``(K, 3)`` of a manoeuvre scenario, Smac-style headings.

    Raises:
        PathError: the vehicle cannot drive the manoeuvre (the message says why).
    """
    return MANOEUVRE_SCENARIOS[name](resolve(dict(values)))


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
    values: dict[str, Any]  # the parameters the run used (allow_reversing true)
    controller: str  # "mpc" or a baseline's name
    initial_command: np.ndarray  # [v (m/s), alpha (rad)] the rate limits started from


def _segment_of(step: TrackingStep) -> int:
    return -1 if step.reference is None else int(step.reference.progress.segment)


def run_manoeuvre(poses: np.ndarray, values: Mapping[str, Any], duration: float = 120.0,
                  controller: str = "mpc", gains: Mapping[str, float] | None = None,
                  settle: float = 0.0) -> ManoeuvreRun:
    """Drive the path of ``poses`` from rest at its start, until the goal.

    ``controller``: the MPC, or a baseline of :data:`~mpc_tracker.sim.baselines.BASELINES`
    with keyword ``gains``.

    ``values`` are schema overrides (``allow_reversing`` is set); the plant is the one they
    name. Metrics per direction segment: RMS and max distance of the true antenna point to
    that segment while it was tracked, the commanded speeds' signs; per cusp the distance of
    the antenna from the cusp when the next segment began (``cusp_stop_errors_m``, None:
    never reached); at the end the goal errors.

    The run ends at the step the goal is reached, the car perhaps still rolling. ``settle``
    (s) > 0 simulates that long on while the controller holds the car, and adds
    ``settled_goal_position_error_m`` / ``settled_goal_heading_error_rad``: the pose where
    the car came to rest. Every other metric is of the steps up to the goal, as without it.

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

    goal_steps = 0

    def finished(step: TrackingStep) -> bool:
        nonlocal goal_steps
        if step.status == "goal_reached":
            goal_steps += 1
            return (goal_steps - 1) * settings.step_time >= settle
        return step.status == "reference_warning"

    log = run_closed_loop(tracker, plant, duration, until=finished)
    poses = np.asarray(poses, dtype=float)
    judged = _until_goal(log)
    metrics = manoeuvre_metrics(reference, judged, poses, values)
    if settle > 0.0:
        rest = goal_errors(log.states[-1], GoalChecker.for_path(poses, values))
        metrics.update({f"settled_{name}": value for name, value in rest.items()})
    return ManoeuvreRun(poses, reference, log, metrics, dict(values), controller,
                        np.array([0.0, steering]))


def _until_goal(log: SimulationLog) -> SimulationLog:
    """The steps of ``log`` up to the first that reached the goal (all if none did)."""
    last = next((k for k, step in enumerate(log.steps) if step.status == "goal_reached"),
                len(log.steps) - 1)
    if last == len(log.steps) - 1:
        return log
    return SimulationLog(**{name: getattr(log, name)[:last + 1]
                            for name in ("times", "states", "measured", "commands", "applied",
                                         "steps", "twists", "plan_violations")})


def manoeuvre_metrics(reference: SegmentedReference, log: SimulationLog, poses: np.ndarray,
                      values: Mapping[str, Any]) -> dict[str, Any]:
    """Per segment and cusp numbers of a run (see :func:`run_manoeuvre`).

    Besides the rows per segment: :func:`~mpc_tracker.analysis.metrics.segmented_path_metrics`
    (the cross-track errors, each command against its own segment's bounds, the cusp stops,
    the goal errors), as ``mpc-tracker evaluate`` computes them from the run's bag.
    """
    settings = MpcSettings.from_parameters(values)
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
    goal_reached = any(step.status == "goal_reached" for step in log.steps)
    compute_times = np.array([step.mpc.compute_time_s for step in log.steps
                              if step.mpc is not None])
    metrics = segmented_path_metrics(
        reference, np.maximum(segment, 0), states, commands, settings,
        GoalChecker.for_path(poses, values), goal_reached, solver_failure_count(log),
        compute_times, log.plan_violations)
    metrics.update({
        "segments": rows,
        "duration_s": float(log.times[-1]) if log.times else 0.0,
    })
    return metrics
