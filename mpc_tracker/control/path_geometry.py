# SPDX-License-Identifier: Apache-2.0
"""Geometry of an antenna path: arc-length resampling, curvature, heading.

A path is a list of GPS-antenna positions, conditioned by
:mod:`~mpc_tracker.control.path_waypoints`. It becomes a :class:`PathGeometry`: points
``(M, 2)`` every ``resolution`` metres of arc length on a cubic spline through the (optionally
smoothed) waypoints, with the tangent angle and curvature of that spline. The vehicle heading
along an antenna path is not the tangent when the antenna sits off the rear axle:
:func:`heading_along` integrates its first-order ODE in the stable direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from mpc_tracker.control.arrays import FloatArray, IntArray
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_waypoints import (
    DUPLICATE_TOLERANCE_M,
    HEADING_STEP_M,
    NOISE_THRESHOLD_M,
    PathError,
    check_waypoints,
    condition_waypoints,
    distinct_points,
    is_closed,
    smooth_waypoints,
)


@dataclass(frozen=True)
class PathGeometry:
    """A resampled antenna path; all arrays have one row per sample."""

    s: FloatArray  # (M,) arc length (m) from the start, s[0] = 0, s[-1] = length
    xy: FloatArray  # (M, 2) antenna positions (m); for closed paths xy[-1] == xy[0]
    tangent: FloatArray  # (M,) direction of travel (rad), continuous (unwrapped)
    curvature: FloatArray  # (M,) signed curvature (1/m), left turns positive
    closed: bool
    noise: float = 0.0  # estimated waypoint jitter (m) when the waypoints were conditioned

    @property
    def length(self) -> float:
        """Arc length (m)."""
        return float(self.s[-1])


@dataclass(frozen=True)
class Heading:
    """Vehicle heading along a path and what follows from it for the inputs."""

    heading: FloatArray  # (M,) phi (rad), continuous
    heading_rate: FloatArray  # (M,) dphi/ds (rad/m)
    speed_ratio: FloatArray  # (M,) rear-axle speed / antenna speed, v/w
    steering: FloatArray  # (M,) steering angle alpha (rad) of steady driving there


def build_geometry(
    xy: FloatArray,
    resolution: float = 0.1,
    smoothing: float = 0.0,
    closed: bool | None = None,
    condition: bool = False,
    max_samples: int | None = None,
) -> PathGeometry:
    """Resample waypoints ``(K, 2)`` every ``resolution`` m of arc length.

    A cubic spline over chord length runs through the distinct (optionally smoothed)
    waypoints: not-a-knot ends for an open path (a natural end would force zero curvature
    there), periodic for a closed one. Curvature comes from the spline's derivatives, so
    uneven spacing does not bias it. With ``condition`` noisy waypoints are first smoothed
    by :func:`condition_waypoints`. ``max_samples`` bounds the work: a path needing more
    samples is refused before anything of that size is allocated.
    """
    xy = check_waypoints(xy)
    xy = xy[distinct_points(xy)]
    if closed is None:
        closed = is_closed(xy)
    if closed:
        if math.hypot(*(xy[-1] - xy[0])) < DUPLICATE_TOLERANCE_M:
            xy = xy[:-1]
        if len(xy) < 3:
            closed = False
    if max_samples is not None:
        polyline = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        if closed:
            polyline += math.hypot(*(xy[-1] - xy[0]))
        needed = polyline / resolution
        if not needed <= max_samples:
            raise PathError(
                f"path of {polyline:.4g} m at path_resolution {resolution:.4g} m needs "
                f"{needed:.4g} samples, more than path_max_samples {max_samples:.4g}"
            )
    noise = 0.0
    if condition:
        xy, noise = condition_waypoints(xy, closed)
        if noise < NOISE_THRESHOLD_M:
            noise = 0.0
    xy = smooth_waypoints(xy, smoothing, closed)
    xy = xy[distinct_points(xy)]
    if len(xy) < 2:
        raise PathError("path has no length once its waypoints are merged and smoothed")
    if closed and len(xy) < 3:
        closed = False
    if closed:
        xy = np.vstack((xy, xy[:1]))
    chord = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    if len(xy) == 2:
        spline = CubicSpline(chord, xy, bc_type="not-a-knot")
    else:
        spline = CubicSpline(chord, xy, bc_type="periodic" if closed else "not-a-knot")
    # Arc length of the spline on a fine grid, then uniform samples in arc length.
    fine_count = max(int(math.ceil(chord[-1] / (0.25 * resolution))), 8) + 1
    fine_u = np.unique(np.concatenate((np.linspace(0.0, chord[-1], fine_count), chord)))
    fine_xy = spline(fine_u)
    fine_s = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(fine_xy, axis=0).T))))
    length = fine_s[-1]
    if not math.isfinite(length) or (max_samples is not None
                                     and length / resolution > 2.0 * max_samples):
        raise PathError(
            f"path spline is {length:.4g} m long at path_resolution {resolution:.4g} m: "
            f"more than path_max_samples {max_samples} samples"
        )
    count = max(int(math.ceil(length / resolution)), 1) + 1
    s = np.linspace(0.0, length, count)
    u = np.interp(s, fine_s, fine_u)
    points = spline(u)
    first, second = spline(u, 1), spline(u, 2)
    speed = np.hypot(first[:, 0], first[:, 1])
    speed = np.maximum(speed, 1e-12)
    curvature = (first[:, 0] * second[:, 1] - first[:, 1] * second[:, 0]) / speed**3
    tangent = np.unwrap(np.arctan2(first[:, 1], first[:, 0]))
    if closed:
        points[-1] = points[0]
    return PathGeometry(s=s, xy=points, tangent=tangent, curvature=curvature, closed=closed,
                        noise=noise)


def heading_along(path: PathGeometry, geometry: VehicleGeometry) -> Heading:
    """Vehicle heading whose antenna (offsets a, b) moves along ``path`` driving forward.

    With ``beta = tangent - phi`` the antenna velocity ``(v - b w) h + a w n`` gives
    ``dphi/ds = sin(beta) / a``: a trailer-like ODE, stable forward in s for a > 0 and
    backward for a < 0. It is integrated in its stable direction with Strang splitting and
    the exact solution of the relaxation ``dbeta/ds = -sin(beta)/a``
    (``tan(beta/2)`` decays as ``exp(-s/a)``), so it is stable for any step and any a.
    The start (or, for a < 0, the end) takes the steady-state angle ``asin(a kappa)``; a
    closed path is integrated round until the heading repeats. For a = 0 the heading is
    the tangent. Then ``v = w (cos beta + b dphi/ds)`` and
    ``tan(alpha) = L dphi/ds / (cos beta + b dphi/ds)``.
    """
    a, b, wheelbase = geometry.gps_offset_forward, geometry.gps_offset_left, geometry.wheelbase
    tangent, curvature = path.tangent, path.curvature
    count = len(tangent)
    if abs(a) < 1e-9:
        beta = np.zeros(count)
        heading_rate = curvature.copy()
    else:
        forward = a > 0.0
        # Samples denser than HEADING_STEP_M are integrated every 0.1 m (the exact
        # relaxation is stable for any step) and interpolated: the loop is per step.
        spacing = path.length / max(count - 1, 1)
        stride = max(int(0.1 // spacing), 1) if 0.0 < spacing < HEADING_STEP_M else 1
        order = np.arange(0, count, stride)
        if order[-1] != count - 1:
            order = np.append(order, count - 1)
        if not forward:
            order = order[::-1]
        steady = math.asin(float(np.clip(a * curvature[order[0]], -0.999, 0.999)))
        beta = np.empty(count)
        start = steady
        for _ in range(4 if path.closed else 1):
            previous_start = start
            beta[order[0]] = start
            _relax_along(beta, tangent, path.s, a, order)
            start = beta[order[-1]]
            if path.closed and abs(start - previous_start) < 1e-12:
                break
        if stride > 1:
            known = np.sort(order)
            beta = np.interp(path.s, path.s[known], beta[known])
        heading_rate = np.sin(beta) / a
    heading = tangent - beta
    speed_ratio = np.cos(beta) + b * heading_rate
    steering = np.arctan2(wheelbase * heading_rate, speed_ratio)
    steering = np.where(speed_ratio > 0.0, steering, np.nan)
    return Heading(heading=heading, heading_rate=heading_rate, speed_ratio=speed_ratio,
                   steering=steering)


def _relax_along(
    beta: FloatArray, tangent: FloatArray, s: FloatArray, a: float, order: IntArray
) -> None:
    """Fill ``beta`` along ``order`` from its first entry (see :func:`heading_along`)."""
    value = float(beta[order[0]])
    for previous, current in zip(order[:-1], order[1:], strict=True):
        step = float(s[current] - s[previous])  # negative when integrating backwards
        # Substeps of at most a/50 keep the splitting error below 1e-6 rad (at most 50).
        substeps = min(max(int(math.ceil(abs(step) / (0.02 * abs(a)))), 1), 50)
        turn = float(tangent[current] - tangent[previous]) / substeps
        decay = math.exp(-step / (a * substeps))
        for _ in range(substeps):
            value += 0.5 * turn
            value = 2.0 * math.atan(math.tan(0.5 * value) * decay)
            value += 0.5 * turn
        beta[current] = value
