# SPDX-License-Identifier: Apache-2.0
"""Speed along a path: cruise speed, lateral-acceleration limit, acceleration limits, stop.

The profile is the antenna's speed ``w(s)`` (m/s) at each sample of arc length ``s``: the
largest speed that respects every cap at every sample and changes no faster than the
acceleration and deceleration limits allow (``w^2`` changes by at most ``2 a ds``). An open
path ends at rest; a closed path's profile is periodic.
"""

from __future__ import annotations

import math

import numpy as np


def curvature_speed_cap(curvature: np.ndarray, lateral_acceleration: float) -> np.ndarray:
    """``sqrt(a_lat / |kappa|)`` (m/s), infinite on straights."""
    magnitude = np.abs(np.asarray(curvature, dtype=float))
    with np.errstate(divide="ignore"):
        return np.where(magnitude > 1e-9, np.sqrt(lateral_acceleration / magnitude), np.inf)


def speed_profile(
    s: np.ndarray,
    cruise_speed: float,
    caps: np.ndarray | None = None,
    acceleration: float = 1.0,
    deceleration: float = 1.0,
    closed: bool = False,
    start_speed: float | None = None,
    end_speed: float = 0.0,
) -> np.ndarray:
    """Speed ``(M,)`` (m/s) at the samples ``s`` (M,) (m).

    ``caps`` (M,) are per-sample upper bounds (lateral acceleration, steering rate, speed
    limit); ``start_speed`` None leaves the start free (the caller ramps up from rest),
    ``end_speed`` applies to open paths.
    """
    s = np.asarray(s, dtype=float)
    speed: np.ndarray = np.full(s.shape, float(cruise_speed))
    if caps is not None:
        speed = np.minimum(speed, np.nan_to_num(np.asarray(caps, dtype=float), nan=0.0))
    speed = np.maximum(speed, 0.0)
    steps = np.diff(s)
    if closed:
        return _periodic(speed, steps, acceleration, deceleration)
    speed[-1] = min(speed[-1], end_speed)
    if start_speed is not None:
        speed[0] = min(speed[0], start_speed)
    _backward(speed, steps, deceleration)
    _forward(speed, steps, acceleration)
    return speed


def _forward(speed: np.ndarray, steps: np.ndarray, acceleration: float) -> None:
    for i in range(1, len(speed)):
        reachable = math.sqrt(speed[i - 1] ** 2 + 2.0 * acceleration * steps[i - 1])
        if speed[i] > reachable:
            speed[i] = reachable


def _backward(speed: np.ndarray, steps: np.ndarray, deceleration: float) -> None:
    for i in range(len(speed) - 2, -1, -1):
        reachable = math.sqrt(speed[i + 1] ** 2 + 2.0 * deceleration * steps[i])
        if speed[i] > reachable:
            speed[i] = reachable


def _periodic(
    speed: np.ndarray, steps: np.ndarray, acceleration: float, deceleration: float
) -> np.ndarray:
    """Both passes over three laps; the middle lap is the periodic profile."""
    laps = np.concatenate((speed[:-1], speed[:-1], speed))
    lap_steps = np.concatenate((steps, steps, steps))
    _backward(laps, lap_steps, deceleration)
    _forward(laps, lap_steps, acceleration)
    count = len(speed) - 1
    middle = laps[count : 2 * count + 1].copy()
    middle[-1] = middle[0]
    return middle


def travel_time(s: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Time (s) to reach each sample from the first, at constant acceleration in between."""
    steps = np.diff(np.asarray(s, dtype=float))
    mean = 0.5 * (speed[:-1] + speed[1:])
    with np.errstate(divide="ignore"):
        durations = np.where(mean > 1e-9, steps / np.maximum(mean, 1e-9), np.inf)
    return np.concatenate(([0.0], np.cumsum(durations)))
