# SPDX-License-Identifier: Apache-2.0
"""Values along a path at arc lengths, fitted once per path so each look-up is cheap."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.path_geometry import PathGeometry
from mpc_tracker.control.path_search import project

__all__ = ["PathPieces", "arc_length_of_waypoints", "profile_lookup"]


class PathPieces:
    """A path's samples as one polynomial per segment: a lookup is a search and Horner's rule.

    Between samples ``i`` and ``i + 1`` (``u`` from 0 to 1 across the segment) the position
    is the cubic Hermite curve through the samples with their unit tangents, so a curve is
    not cut by chords (a 0.1 m spacing on a 10 m radius would otherwise be off by 0.1 mm);
    heading and steady steering are linear. The coefficients are fitted once per path, so
    a horizon's lookup costs a handful of numpy calls whatever its length.
    """

    ROWS = ("x", "y", "heading", "steering")  # what a lookup returns, in this order

    def __init__(self, path: PathGeometry, heading: FloatArray, steering: FloatArray) -> None:
        width = np.diff(path.s)
        start, rise = path.xy[:-1].T, (path.xy[1:] - path.xy[:-1]).T
        unit_tangent = np.stack((np.cos(path.tangent), np.sin(path.tangent)))
        start_slope = width * unit_tangent[:, :-1]  # d(xy)/du at u = 0, (2, M-1)
        end_slope = width * unit_tangent[:, 1:]  # and at u = 1
        # coefficients[p, row, i] multiplies u**p on segment i: the Hermite basis by powers
        # of u. Segments last, so a lookup gathers contiguous rows.
        coefficients = np.zeros((4, len(self.ROWS), len(width)))
        coefficients[0, :2] = start
        coefficients[1, :2] = start_slope
        coefficients[2, :2] = 3.0 * rise - 2.0 * start_slope - end_slope
        coefficients[3, :2] = -2.0 * rise + start_slope + end_slope
        for row, values in ((2, heading), (3, steering)):
            coefficients[0, row] = values[:-1]
            coefficients[1, row] = values[1:] - values[:-1]
        self.coefficients = coefficients  # (4, 4, M-1) [power of u, row, segment]
        # Searching the interior knots gives the segment index already clamped to [0, M-2].
        self._interior_knots = path.s[1:-1]
        self._segment_start, self._segment_width = path.s[:-1], width

    def __call__(self, s: FloatArray) -> FloatArray:
        """Values ``(4, len(s))`` (:attr:`ROWS`) at arc lengths ``s`` (m) in [0, length].

        The search finds the segment that contains each ``s``, so ``u`` is in [0, 1] (to a
        rounding error) and needs no clipping.
        """
        segment = self._interior_knots.searchsorted(s, "right")
        u = (s - self._segment_start.take(segment)) / self._segment_width.take(segment)
        c0, c1, c2, c3 = self.coefficients.take(segment, axis=2)
        values: FloatArray = c0 + u * (c1 + u * (c2 + u * c3))
        return values


def profile_lookup(
    speed: FloatArray, spacing: float, length: float, closed: bool
) -> Callable[[float], float]:
    """Speed (m/s) at an arc length (m) from a profile ``speed`` sampled every ``spacing`` m.

    A closure over Python floats and lists: it runs twice per horizon step, where numpy
    scalars and attribute look-ups would cost several times its arithmetic.
    """
    speeds: list[float] = speed.tolist()
    rises: list[float] = np.diff(speed).tolist()  # from each sample to the next
    last = len(rises) - 1  # the last segment

    def speed_at(s: float) -> float:
        local = s % length if closed else min(max(s, 0.0), length)
        position = local / spacing
        index = int(position)
        if index > last:
            index = last
        return speeds[index] + (position - index) * rises[index]

    return speed_at


def arc_length_of_waypoints(xy: FloatArray, path: PathGeometry) -> FloatArray:
    """Arc length (m) along ``path`` of each waypoint (nearest foot, searched in order)."""
    result = np.empty(len(xy))
    segment = 0
    last = len(path.s) - 1
    for i, point in enumerate(xy):
        window_end = min(segment + 400, last)
        arc, _, segment = project(path.xy, path.s, point, segment, max(window_end, segment + 1))
        result[i] = arc
    return np.maximum.accumulate(result)
