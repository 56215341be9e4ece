# SPDX-License-Identifier: Apache-2.0
"""How well a run tracked: the numbers written to metrics.json."""

from __future__ import annotations

from typing import Any

import numpy as np

from mpc_tracker.control.model import wrap_angle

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


def count_violations(
    commands: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tolerance: float = VIOLATION_TOLERANCE,
) -> int:
    """Commands (K, 2) with any component outside ``[lower, upper]`` by more than ``tolerance``."""
    outside = (commands < lower - tolerance) | (commands > upper + tolerance)
    return int(np.count_nonzero(outside.any(axis=1)))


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
) -> dict[str, Any]:
    """Position and heading errors against a time-indexed reference, limits, solver health."""
    position_errors = np.hypot(*(states[:, :2] - reference_states[:, :2]).T)
    heading_errors = wrap_angle(states[:, 2] - reference_states[:, 2])
    return {
        "position_error_rms_m": float(np.sqrt(np.mean(position_errors**2))),
        "position_error_max_m": float(np.max(position_errors)),
        "position_error_final_m": float(position_errors[-1]),
        "heading_error_final_rad": float(abs(heading_errors[-1])),
        "settling_time_s": settling_time(times, position_errors, SETTLING_THRESHOLD_M),
        "constraint_violations": count_violations(commands, input_lower, input_upper),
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
) -> dict[str, Any]:
    """Cross-track errors (distance of the true antenna point to the path), goal, limits."""
    errors = np.asarray(cross_track_errors, dtype=float)
    return {
        "cross_track_rms_m": float(np.sqrt(np.mean(errors**2))),
        "cross_track_max_m": float(np.max(errors)),
        "goal_reached": bool(goal_reached),
        "constraint_violations": count_violations(commands, input_lower, input_upper),
        "solver_failures": int(solver_failures),
        "solve_time_ms": timing_summary(np.asarray(solve_times_s, dtype=float)),
    }
