# SPDX-License-Identifier: Apache-2.0
"""Progress along a geometric path: where the robot is on it and since when it drives.

A path reference keeps no memory between horizons: the caller holds a :class:`PathProgress`,
passes it to each horizon and keeps the one the horizon returns. That keeps a reference a
pure query (the same call gives the same answer) and makes the state a small value with a
meaning outside one path object: an arc length along the path and two times on the
horizon's clock, which a new version of the path can take over.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.path_search import PathSearch
from mpc_tracker.control.speed_profile import ramp_speed

__all__ = ["START", "PathProgress", "locate", "ramped_positions"]


@dataclass(frozen=True)
class PathProgress:
    """What a path reference needs to remember between horizons.

    The nearest point is searched in a window around ``arc_m``, so a self-crossing path
    never jumps branches; the window grows with the time since ``time``, as far as the robot
    can have driven. The speed is ramped up from rest since ``ramp_start``.
    """

    # Arc length (m) reached along the path, laps of a closed path included (unrolled);
    # None before the robot was first found on the path: then the whole path is searched.
    arc_m: float | None = None
    # Time (s) of the last horizon that looked for the robot.
    time: float | None = None
    # Time (s) at which the speed ramp from rest began; None while stopped (the next
    # horizon that drives starts the ramp).
    ramp_start: float | None = None
    # Direction segment tracked (a path with cusps, driven forward and in reverse); 0 else.
    segment: int = 0

    @property
    def progress_m(self) -> float:
        """``arc_m``, NaN before the robot was found on the path."""
        return math.nan if self.arc_m is None else self.arc_m


START = PathProgress()
"""No progress: search the whole path, ramp up from rest (a new path, a first start)."""

SEARCH_BEHIND_M = 1.0  # how far progress may go back (noise, a robot backing off)
SEARCH_AHEAD_M = 2.0  # plus the distance drivable since the previous horizon


def locate(
    search: PathSearch,
    progress: PathProgress,
    time: float,
    point: FloatArray,
    heading: float,
    speed_limit: float,
    max_distance: float,
) -> tuple[float, float]:
    """Arc length (m, unrolled) and distance (m) of the robot at ``point`` (2,) on the path.

    Searched in a window around ``progress`` reaching ``1.5 * speed_limit`` (m/s) times the
    time since its last horizon ahead; found farther than ``max_distance`` (m) there (a robot
    moved elsewhere), or with no progress yet, the whole path is searched.
    """
    path = search.path
    if progress.arc_m is None:
        return search.anywhere(point, heading, max_distance, SEARCH_BEHIND_M)
    elapsed = 0.0 if progress.time is None else max(time - progress.time, 0.0)
    reach = SEARCH_AHEAD_M + 1.5 * speed_limit * elapsed
    low, high = progress.arc_m - SEARCH_BEHIND_M, progress.arc_m + reach
    arc, distance = search.window(point, low, high)
    if distance > max_distance:
        found, found_distance = search.anywhere(point, heading, max_distance, SEARCH_BEHIND_M)
        if found_distance <= max_distance:
            laps = math.floor(progress.arc_m / path.length) if path.closed else 0
            return found + laps * path.length, found_distance
    return arc, distance


def ramped_positions(
    speed_at: Callable[[float], float],
    arc: float,
    time: float,
    ramp_start: float,
    ramp_rate: float,
    end: float | None,
    steps: int,
    step_time: float,
    caps: list[float] | None = None,
    speed_time_constant: float = 0.0,
) -> list[float]:
    """Arc lengths (m) of a horizon's ``steps + 1`` states from ``arc`` at ``time`` (s).

    Each step is the midpoint rule through the profile speed ``speed_at(s)`` (m/s), capped
    by the ramp from rest since ``ramp_start`` (:func:`~mpc_tracker.control.speed_profile.
    ramp_speed` at ``ramp_rate`` (m/s^2) with the speed loop's ``speed_time_constant`` (s)), and by
    ``caps`` (m/s, a speed limit at each half step: ``2 steps`` values; None: none). Positions
    stop at ``end`` (m, an open path's length; None: no end). Plain floats and comparisons
    instead of min(): the loop does two profile look-ups per step.
    """
    clamp, length = end is not None, end if end is not None else 0.0
    lag = speed_time_constant
    position, positions = arc, [arc]
    for k in range(steps):
        elapsed = time + k * step_time - ramp_start
        speed = speed_at(position)
        ramp = ramp_rate * elapsed if lag <= 0.0 else ramp_speed(elapsed, ramp_rate, lag)
        if caps is not None and caps[2 * k] < ramp:
            ramp = caps[2 * k]
        if ramp < speed:
            speed = ramp
        middle = position + 0.5 * step_time * speed
        speed = speed_at(middle)
        half = elapsed + 0.5 * step_time
        ramp = ramp_rate * half if lag <= 0.0 else ramp_speed(half, ramp_rate, lag)
        if caps is not None and caps[2 * k + 1] < ramp:
            ramp = caps[2 * k + 1]
        if ramp < speed:
            speed = ramp
        position += step_time * speed
        if clamp and position > length:
            position = length
        positions.append(position)
    return positions
