# SPDX-License-Identifier: Apache-2.0
"""The nearest point of a path to a point: in a window of arc length, or anywhere.

The window search runs every control step, so its segments are kept as complex numbers
``x + iy`` (a window's arithmetic then takes half the numpy calls) and a closed path's copy
holds two laps, so a window across the start of the loop is a slice too.
"""

from __future__ import annotations

import math

import numpy as np

from mpc_tracker.control.arrays import FloatArray, IntArray
from mpc_tracker.control.path_geometry import PathGeometry

__all__ = ["PathSearch", "distance_to_polyline", "nearest_segment", "project"]


class PathSearch:
    """Nearest-point queries on one path; arc lengths of closed paths run on over laps."""

    def __init__(self, path: PathGeometry, heading: FloatArray) -> None:
        """``heading`` (M,) is the vehicle heading (rad) along the path's samples."""
        self.path = path
        self._closed = path.closed
        self._segment_count = len(path.s) - 1
        self._spacing = path.length / self._segment_count
        self._heading = heading[:-1]
        # The whole-path search's segments: start, vector and squared length.
        self._segment_start = path.xy[:-1]
        self._segment = np.diff(path.xy, axis=0)
        self._segment_length_sq = np.maximum(
            np.einsum("ij,ij->i", self._segment, self._segment), 1e-18)
        laps = 2 if path.closed else 1
        self._window_start = np.tile(self._segment_start @ [1.0, 1.0j], laps)
        self._window_vector = np.tile(self._segment @ [1.0, 1.0j], laps)
        self._window_vector_conj = self._window_vector.conj()
        self._window_length_sq = np.tile(self._segment_length_sq, laps)

    def window(self, point: FloatArray, low: float, high: float) -> tuple[float, float]:
        """Nearest foot within unrolled arc lengths [low, high]: (arc length, distance)."""
        segments, step = self._segment_count, self._spacing
        first = int(math.floor(low / step))
        last = int(math.ceil(high / step))
        window: slice | IntArray
        if not self._closed:
            first, last = max(first, 0), min(max(last, first + 1), segments)
            window = slice(first, last)
        else:
            begin = first % segments  # unrolled segment k is segment k % segments
            end = begin + last - first
            if end <= 2 * segments:
                window = slice(begin, end)
            else:  # a window longer than a lap (a long pause between calls)
                window = np.arange(first, last) % segments
        vector = self._window_vector[window]
        to_point = complex(point[0], point[1]) - self._window_start[window]
        # Re(to_point * conj(vector)) is the dot product of the two.
        fraction = (to_point * self._window_vector_conj[window]).real
        fraction /= self._window_length_sq[window]
        np.minimum(np.maximum(fraction, 0.0, out=fraction), 1.0, out=fraction)
        distance = np.abs(to_point - fraction * vector)
        best = int(distance.argmin())
        if not self._closed:
            segment = first + best
            arc_start, arc_end = self.path.s[segment], self.path.s[segment + 1]
        else:
            arc_start, arc_end = first * step + step * best, first * step + step * (best + 1)
        arc = arc_start + fraction[best] * (arc_end - arc_start)
        return float(arc), float(distance[best])

    def anywhere(
        self, point: FloatArray, heading: float, misaligned_penalty: float, behind: float
    ) -> tuple[float, float]:
        """Nearest point of the whole path, preferring where the path heads like the robot.

        Segments heading more than 90 degrees away from ``heading`` (rad) count
        ``misaligned_penalty`` (m) farther. On a closed path a point within ``behind`` (m)
        before the end of the loop is given a negative arc length: the lap has not begun.
        """
        path = self.path
        start, direction = self._segment_start, self._segment
        length_sq = self._segment_length_sq
        fraction = np.clip(np.einsum("ij,ij->i", point - start, direction) / length_sq, 0, 1)
        distance = np.hypot(*(point - start - fraction[:, None] * direction).T)
        aligned = np.cos(self._heading - heading) > 0.0
        penalised = distance + np.where(aligned, 0.0, misaligned_penalty)
        best = int(np.argmin(penalised))
        arc = float(path.s[best] + fraction[best] * (path.s[best + 1] - path.s[best]))
        if path.closed and arc >= path.length - behind:
            arc -= path.length
        return arc, float(distance[best])


def project(
    xy: FloatArray, s: FloatArray, point: FloatArray, first: int, last: int
) -> tuple[float, float, int]:
    """Nearest point to ``point`` on segments ``first .. last-1`` of a polyline.

    Returns (arc length of the foot, distance, segment index). Indices may run past the end
    of a closed path's samples; they are taken modulo the segment count by the caller.
    """
    segment, fraction, distance = nearest_segment(xy, point, first, last)
    arc = s[segment] + fraction * (s[segment + 1] - s[segment])
    return float(arc), distance, segment


def nearest_segment(xy: FloatArray, point: FloatArray, first: int, last: int
                    ) -> tuple[int, float, float]:
    """Segment, fraction along it and distance (m) of the point nearest ``point``.

    Searched on segments ``first .. last-1`` of the polyline ``xy``.
    """
    segments = np.arange(first, last)
    start, end = xy[segments], xy[segments + 1]
    direction = end - start
    length_sq = np.maximum(np.einsum("ij,ij->i", direction, direction), 1e-18)
    fraction = np.clip(np.einsum("ij,ij->i", point - start, direction) / length_sq, 0.0, 1.0)
    foot = start + fraction[:, None] * direction
    distance = np.hypot(*(point - foot).T)
    best = int(np.argmin(distance))
    return int(segments[best]), float(fraction[best]), float(distance[best])


def distance_to_polyline(xy: FloatArray, points: FloatArray, chunk: int = 256) -> FloatArray:
    """Distance (m) of each of ``points`` (P, 2) to the polyline ``xy`` (M, 2)."""
    points = np.atleast_2d(np.asarray(points, dtype=float))
    start, direction = xy[:-1], np.diff(xy, axis=0)
    length_sq = np.maximum(np.einsum("ij,ij->i", direction, direction), 1e-18)
    result = np.empty(len(points))
    for begin in range(0, len(points), chunk):
        block = points[begin : begin + chunk]
        relative = block[:, None, :] - start[None, :, :]
        fraction = np.clip(np.einsum("pij,ij->pi", relative, direction) / length_sq, 0.0, 1.0)
        offset = relative - fraction[:, :, None] * direction[None, :, :]
        result[begin : begin + chunk] = np.sqrt(np.min(np.einsum("pij,pij->pi", offset, offset),
                                                       axis=1))
    return result
