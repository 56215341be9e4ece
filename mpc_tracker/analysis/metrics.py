# SPDX-License-Identifier: Apache-2.0
"""How well a run tracked: the numbers written to metrics.json."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from mpc_tracker.control.goal_checks import GoalChecker
from mpc_tracker.control.model import wrap_angle
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reversing import SegmentedReference

SETTLING_THRESHOLD_M = 0.05
VIOLATION_TOLERANCE = 1e-6


def settling_time(times: np.ndarray, errors: np.ndarray, threshold: float) -> float | None:
    """First time (s) after which ``errors`` stay below ``threshold``; None if never."""
    above = np.nonzero(errors >= threshold)[0]
    if above.size == 0:
        return float(times[0])
    if above[-1] + 1 >= len(times):
        return None
    return float(times[above[-1] + 1])


def plan_violates_limits(
    plan: np.ndarray,
    settings: MpcSettings,
    previous: np.ndarray | None,
    elapsed: float | None = None,
    tolerance: float | None = None,
    direction: int = 1,
) -> bool:
    """True when a raw QP plan (N, 2) leaves the input bounds or the rate limits.

    The bounds are those of a segment driven forward (``direction`` +1) or in reverse (-1).

    The rate limits are the MPC's: the first input may move from ``previous`` (the command
    applied, clipped to the bounds; None: no limit) by ``elapsed`` seconds' worth (default
    one step), each later one from its predecessor by one step's worth. Checked on the
    solution before the controller clips it, since the clipped command holds by construction.
    A solution is feasible only to OSQP's tolerance (absolute plus relative to rows of order
    1-10 here): the default ``tolerance`` is ten times the solver's.
    """
    if tolerance is None:
        tolerance = 10.0 * settings.solver_tolerance
    plan = np.asarray(plan, dtype=float)
    lower, upper = settings.input_bounds(direction)
    if np.any((plan < lower - tolerance) | (plan > upper + tolerance)):
        return True
    step_window = settings.input_rate_limit * settings.step_time
    if np.any(np.abs(np.diff(plan, axis=0)) > step_window + tolerance):
        return True
    if previous is None:
        return False
    start = np.clip(np.asarray(previous, dtype=float), lower, upper)
    seconds = settings.step_time if elapsed is None else elapsed
    first_window = settings.input_rate_limit * max(seconds, 1e-3)
    return bool(np.any(np.abs(plan[0] - start) > first_window + tolerance))


def count_violations(
    commands: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    plan_violations: Sequence[bool] | None = None,
    tolerance: float = VIOLATION_TOLERANCE,
) -> int:
    """Steps whose command is out of bounds or whose raw plan broke a bound or rate limit."""
    outside = (commands < lower - tolerance) | (commands > upper + tolerance)
    bad = outside.any(axis=1)
    if plan_violations is not None:
        bad = bad | np.asarray(plan_violations, dtype=bool)
    return int(np.count_nonzero(bad))


def timing_summary(seconds: np.ndarray) -> dict[str, float]:
    """Median, 99th percentile and maximum, in milliseconds."""
    if seconds.size == 0:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan")}
    ms = 1e3 * seconds
    return {
        "median": float(np.median(ms)),
        "p99": float(np.percentile(ms, 99)),
        "max": float(np.max(ms)),
    }


def tracking_metrics(
    times: np.ndarray,
    states: np.ndarray,
    reference_states: np.ndarray,
    commands: np.ndarray,
    input_lower: np.ndarray,
    input_upper: np.ndarray,
    solver_failures: int,
    solve_times_s: np.ndarray,
    plan_violations: Sequence[bool] | None = None,
) -> dict[str, Any]:
    """Position and heading errors against a time-indexed reference, limits, solver health.

    ``plan_violations`` (one per step, e.g. from :func:`plan_violates_limits`) adds the
    steps whose QP solution broke a limit; without it only the commands are checked.
    """
    position_errors = np.hypot(*(states[:, :2] - reference_states[:, :2]).T)
    heading_errors = wrap_angle(states[:, 2] - reference_states[:, 2])
    return {
        "position_error_rms_m": float(np.sqrt(np.mean(position_errors**2))),
        "position_error_max_m": float(np.max(position_errors)),
        "position_error_final_m": float(position_errors[-1]),
        "heading_error_final_rad": float(abs(heading_errors[-1])),
        "settling_time_s": settling_time(times, position_errors, SETTLING_THRESHOLD_M),
        "constraint_violations": count_violations(commands, input_lower, input_upper,
                                                 plan_violations),
        "solver_failures": int(solver_failures),
        "solve_time_ms": timing_summary(np.asarray(solve_times_s, dtype=float)),
    }


def path_metrics(
    cross_track_errors: np.ndarray,
    commands: np.ndarray,
    input_lower: np.ndarray,
    input_upper: np.ndarray,
    goal_reached: bool,
    solver_failures: int,
    solve_times_s: np.ndarray,
    plan_violations: Sequence[bool] | None = None,
) -> dict[str, Any]:
    """Cross-track errors (distance of the true antenna point to the path), goal, limits.

    ``input_lower`` and ``input_upper`` are (2,), or ``(K, 2)`` per step (a path with
    cusps: :func:`segment_bounds`). ``plan_violations`` as in :func:`tracking_metrics`.
    """
    errors = np.asarray(cross_track_errors, dtype=float)
    return {
        "cross_track_rms_m": float(np.sqrt(np.mean(errors**2))),
        "cross_track_max_m": float(np.max(errors)),
        "goal_reached": bool(goal_reached),
        "constraint_violations": count_violations(commands, input_lower, input_upper,
                                                 plan_violations),
        "solver_failures": int(solver_failures),
        "solve_time_ms": timing_summary(np.asarray(solve_times_s, dtype=float)),
    }


def segment_bounds(settings: MpcSettings, directions: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Input bounds ``(K, 2)`` (lower, upper) of the segment each step drove (+1 or -1).

    A command is judged against its own segment's bounds: ``0 <= v <= speed_limit``
    forward, ``-reverse_speed_limit <= v <= 0`` in reverse (so a negative speed on a
    forward segment is a violation, one on a reverse segment is not).
    """
    directions = np.asarray(directions, dtype=int).reshape(-1)
    lower = np.empty((len(directions), 2))
    upper = np.empty((len(directions), 2))
    for direction in (1, -1):
        chosen = directions == direction if direction < 0 else directions >= 0
        low, high = settings.input_bounds(direction)
        lower[chosen], upper[chosen] = low, high
    return lower, upper


def cusp_metrics(segments: np.ndarray, states: np.ndarray, cusp_points: np.ndarray,
                 cusp_tolerance: float) -> dict[str, Any]:
    """How the robot stopped at each cusp: where it was when the next segment began.

    ``segments`` (K,) the segment tracked per step, ``states`` (K, 3) true antenna states,
    ``cusp_points`` (C, 2) the cusps (m). ``cusp_stop_errors_m`` is the antenna's distance
    from each cusp at its switch (None: never reached); ``cusps_stopped`` the share of the
    path's cusps where that is within ``cusp_tolerance`` (m), None without cusps.
    """
    segments = np.asarray(segments, dtype=int)
    errors: list[float | None] = []
    for index, point in enumerate(np.asarray(cusp_points, dtype=float).reshape(-1, 2)):
        switched = np.flatnonzero(segments > index)
        errors.append(None if switched.size == 0 else
                      float(np.hypot(*(states[switched[0], :2] - point))))
    reached = [error for error in errors if error is not None]
    stopped = sum(1 for error in reached if error <= cusp_tolerance)
    return {
        "cusps": len(errors),
        "cusps_stopped": stopped / len(errors) if errors else None,
        "cusp_stop_error_max_m": max(reached) if reached else None,
        "cusp_stop_errors_m": errors,
    }


def goal_errors(final_state: np.ndarray, goal: GoalChecker) -> dict[str, float | None]:
    """Distance (m) and |heading difference| (rad) of the final antenna pose from the goal.

    The goal is the path's last pose as the controller judges it (``goal``, built with
    :meth:`GoalChecker.for_path`); the heading error is None for a path without
    orientations.
    """
    verdict = GoalChecker(goal.goal, goal.xy_tolerance, goal.yaw_tolerance, False).check(
        np.asarray(final_state, dtype=float))
    heading = verdict.heading_error
    return {"goal_position_error_m": float(verdict.position_error),
            "goal_heading_error_rad": abs(heading) if math.isfinite(heading) else None}


def segment_errors(reference: SegmentedReference, segments: np.ndarray, states: np.ndarray
                   ) -> np.ndarray:
    """Distance (m) of each antenna state ``(K, 3)`` to the segment tracked then ``(K,)``."""
    segments = np.asarray(segments, dtype=int)
    states = np.asarray(states, dtype=float)
    errors = np.empty(len(segments))
    for index in np.unique(segments):
        chosen = segments == index
        errors[chosen] = reference.segment_distance(int(index), states[chosen, :2])
    return errors


def segmented_path_metrics(
    reference: SegmentedReference,
    segments: np.ndarray,
    states: np.ndarray,
    commands: np.ndarray,
    settings: MpcSettings,
    goal: GoalChecker,
    goal_reached: bool,
    solver_failures: int,
    solve_times_s: np.ndarray,
    plan_violations: Sequence[bool] | None = None,
) -> dict[str, Any]:
    """:func:`path_metrics` of a run along a path with cusps, each step on its own segment.

    ``segments`` (K,) is the segment tracked at each step (the offline log's, or
    :func:`~mpc_tracker.control.tracking_step.segments_driven` for a bag): cross-track
    errors are the true antenna's distances to that segment, commands are judged against
    its direction's bounds (:func:`segment_bounds`). Adds :func:`cusp_metrics` and
    :func:`goal_errors` of the last state against ``goal`` (the path's last pose).
    """
    segments = np.asarray(segments, dtype=int)
    states = np.asarray(states, dtype=float)
    errors = segment_errors(reference, segments, states)
    lower, upper = segment_bounds(settings, np.asarray(reference.directions)[segments])
    metrics = path_metrics(errors, commands, lower, upper, goal_reached, solver_failures,
                           solve_times_s, plan_violations)
    metrics.update(cusp_metrics(segments, states, reference.cusp_points(),
                                reference.cusp_tolerance))
    metrics.update(goal_errors(states[-1], goal))
    return metrics
