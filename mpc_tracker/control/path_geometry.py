# SPDX-License-Identifier: Apache-2.0
"""Geometry of an antenna path: cleaning, arc-length resampling, curvature, heading.

A path is a list of GPS-antenna positions. It becomes a :class:`PathGeometry`: points
``(M, 2)`` every ``resolution`` metres of arc length on a cubic spline through the (optionally
smoothed) waypoints, with the tangent angle and curvature of that spline. The vehicle heading
along an antenna path is not the tangent when the antenna sits off the rear axle (DESIGN §2):
:func:`heading_along` integrates its first-order ODE in the stable direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from mpc_tracker.control.model import VehicleGeometry

# Coordinates beyond this (m) are not a position on Earth in any ENU/UTM frame.
COORDINATE_LIMIT_M = 1.0e7
# Consecutive waypoints closer than this (m) are one point.
DUPLICATE_TOLERANCE_M = 1.0e-3
# Travel directions for cusp detection are measured over at least this length (m), so GPS
# noise on densely spaced waypoints does not look like a reversal.
CUSP_SPAN_M = 0.3
# A turn sharper than this at one place (rad) is a reversal: forward driving cannot do it.
CUSP_ANGLE = math.radians(120.0)


class PathError(ValueError):
    """A path that cannot be followed; the message says why in one line."""


@dataclass(frozen=True)
class PathGeometry:
    """A resampled antenna path; all arrays have one row per sample."""

    s: np.ndarray  # (M,) arc length (m) from the start, s[0] = 0, s[-1] = length
    xy: np.ndarray  # (M, 2) antenna positions (m); for closed paths xy[-1] == xy[0]
    tangent: np.ndarray  # (M,) direction of travel (rad), continuous (unwrapped)
    curvature: np.ndarray  # (M,) signed curvature (1/m), left turns positive
    closed: bool

    @property
    def length(self) -> float:
        """Arc length (m)."""
        return float(self.s[-1])


@dataclass(frozen=True)
class Heading:
    """Vehicle heading along a path and what follows from it for the inputs."""

    heading: np.ndarray  # (M,) phi (rad), continuous
    heading_rate: np.ndarray  # (M,) dphi/ds (rad/m)
    speed_ratio: np.ndarray  # (M,) rear-axle speed / antenna speed, v/w
    steering: np.ndarray  # (M,) steering angle alpha (rad) of steady driving there


def check_waypoints(xy: np.ndarray) -> np.ndarray:
    """Validated ``(K, 2)`` float positions, or :class:`PathError` naming what is wrong."""
    xy = np.asarray(xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise PathError(f"path positions must have shape (K, 2), got {xy.shape}")
    if len(xy) == 0:
        raise PathError("path is empty")
    if len(xy) == 1:
        raise PathError("path has 1 pose; at least 2 distinct positions are needed")
    bad = np.nonzero(~np.all(np.isfinite(xy), axis=1))[0]
    if bad.size:
        raise PathError(f"path contains NaN/Inf (pose {int(bad[0])} of {len(xy)})")
    far = np.nonzero(np.any(np.abs(xy) > COORDINATE_LIMIT_M, axis=1))[0]
    if far.size:
        raise PathError(
            f"pose {int(far[0])} lies {np.abs(xy[far[0]]).max():.3g} m from the origin "
            f"(more than {COORDINATE_LIMIT_M:.0e} m): not a position in a map frame"
        )
    if np.all(np.hypot(*(xy - xy[0]).T) < DUPLICATE_TOLERANCE_M):
        raise PathError(f"all {len(xy)} poses are identical: the path has no length")
    return xy


def distinct_points(xy: np.ndarray) -> np.ndarray:
    """Indices of the waypoints kept when consecutive near-duplicates are merged."""
    keep = [0]
    for i in range(1, len(xy)):
        if math.hypot(*(xy[i] - xy[keep[-1]])) >= DUPLICATE_TOLERANCE_M:
            keep.append(i)
    return np.asarray(keep)


def find_outlier(xy: np.ndarray, factor: float = 20.0, minimum_m: float = 50.0) -> int | None:
    """Index of a lone waypoint far off its neighbours (a spike), or None.

    A spike goes out and comes back: both its segments are ``factor`` times longer than the
    gap between its neighbours and longer than ``minimum_m``.
    """
    if len(xy) < 3:
        return None
    before = np.hypot(*(xy[1:-1] - xy[:-2]).T)
    after = np.hypot(*(xy[2:] - xy[1:-1]).T)
    across = np.hypot(*(xy[2:] - xy[:-2]).T)
    spike = (np.minimum(before, after) > np.maximum(factor * across, minimum_m))
    hits = np.nonzero(spike)[0]
    return None if hits.size == 0 else int(hits[0]) + 1


def find_cusp(xy: np.ndarray, yaw: np.ndarray | None = None) -> int | None:
    """Index of the first waypoint where the path reverses (a cusp), or None.

    Geometric: the direction of travel turns by more than 120 degrees at one waypoint, each
    direction measured over at least 0.3 m. From the poses: a known yaw points backwards
    (more than 90 degrees) against the travel direction, which is how planners mark reverse
    segments. Yaws that are all equal on a path that turns are taken as unset (a publisher
    that left the identity quaternion) and ignored.
    """
    count = len(xy)
    cumulative = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    for i in range(1, count - 1):
        back = np.searchsorted(cumulative, cumulative[i] - CUSP_SPAN_M, side="right") - 1
        ahead = np.searchsorted(cumulative, cumulative[i] + CUSP_SPAN_M, side="left")
        back, ahead = max(back, 0), min(ahead, count - 1)
        incoming, outgoing = xy[i] - xy[back], xy[ahead] - xy[i]
        norms = np.hypot(*incoming) * np.hypot(*outgoing)
        if norms <= 0.0:
            continue
        cosine = float(np.dot(incoming, outgoing)) / norms
        if cosine < math.cos(CUSP_ANGLE):
            return i
    if yaw is None:
        return None
    yaw = np.asarray(yaw, dtype=float)
    known = np.isfinite(yaw)
    if not np.any(known):
        return None
    travel = np.arctan2(*np.diff(xy, axis=0)[:, ::-1].T)
    travel = np.append(travel, travel[-1])
    turning = np.ptp(np.unwrap(travel)) > math.radians(10.0)
    if turning and np.ptp(yaw[known]) < 1e-9:
        return None
    backwards = known & (np.cos(yaw - travel) < 0.0)
    hits = np.nonzero(backwards)[0]
    if hits.size == 0:
        return None
    return int(hits[0])


def is_closed(xy: np.ndarray) -> bool:
    """Whether the path ends where it starts (and is long enough to be a loop)."""
    segments = np.hypot(*np.diff(xy, axis=0).T)
    length = float(segments.sum())
    gap = math.hypot(*(xy[-1] - xy[0]))
    if segments.size < 3:
        return False
    # The closing gap is one more waypoint spacing, like those next to it or a typical one.
    spacing = max(1.5 * float(np.median(segments)), 1.5 * max(segments[0], segments[-1]))
    return bool(length > 1.0 and gap <= max(spacing, 1e-3) and gap < 0.05 * length)


def smooth_waypoints(xy: np.ndarray, bandwidth: float, closed: bool) -> np.ndarray:
    """Local quadratic regression of the waypoints over chord length (Gaussian weights).

    Unlike a moving average it does not shrink curves (its bias is of fourth order in the
    bandwidth), so clean waypoints stay where they are to within millimetres.
    """
    if bandwidth <= 0.0 or len(xy) < 4:
        return xy
    u = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    total = u[-1] + (math.hypot(*(xy[-1] - xy[0])) if closed else 0.0)  # one lap
    smoothed = np.empty_like(xy)
    reach = 3.0 * bandwidth
    for i, centre in enumerate(u):
        if closed:
            offsets = (u - centre + 0.5 * total) % total - 0.5 * total
        else:
            offsets = u - centre
        near = np.abs(offsets) <= reach
        if np.count_nonzero(near) < 4:
            smoothed[i] = xy[i]
            continue
        d = offsets[near]
        weights = np.exp(-0.5 * (d / bandwidth) ** 2)
        design = np.stack((np.ones_like(d), d, d * d), axis=1) * np.sqrt(weights)[:, None]
        coefficients, *_ = np.linalg.lstsq(design, xy[near] * np.sqrt(weights)[:, None],
                                           rcond=None)
        smoothed[i] = coefficients[0]
    return smoothed


def build_geometry(
    xy: np.ndarray, resolution: float = 0.1, smoothing: float = 0.0, closed: bool | None = None
) -> PathGeometry:
    """Resample waypoints ``(K, 2)`` every ``resolution`` m of arc length.

    A cubic spline over chord length runs through the distinct (optionally smoothed)
    waypoints: not-a-knot ends for an open path (a natural end would force zero curvature
    there), periodic for a closed one. Curvature comes from the spline's derivatives, so
    uneven spacing does not bias it.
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
    xy = smooth_waypoints(xy, smoothing, closed)
    xy = xy[distinct_points(xy)]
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
    return PathGeometry(s=s, xy=points, tangent=tangent, curvature=curvature, closed=closed)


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
        order = np.arange(count) if forward else np.arange(count)[::-1]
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
        heading_rate = np.sin(beta) / a
    heading = tangent - beta
    speed_ratio = np.cos(beta) + b * heading_rate
    steering = np.arctan2(wheelbase * heading_rate, speed_ratio)
    steering = np.where(speed_ratio > 0.0, steering, np.nan)
    return Heading(heading=heading, heading_rate=heading_rate, speed_ratio=speed_ratio,
                   steering=steering)


def _relax_along(
    beta: np.ndarray, tangent: np.ndarray, s: np.ndarray, a: float, order: np.ndarray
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


def tightest_turns(geometry: VehicleGeometry, steering_limit: float) -> tuple[float, float]:
    """Largest antenna-path curvature (1/m) the vehicle can drive: (left, right), both >= 0.

    In a steady turn of rear-axle radius R the antenna circles at sqrt(a^2 + (R -+ b)^2).
    """
    a, b = geometry.gps_offset_forward, geometry.gps_offset_left
    radius = geometry.wheelbase / math.tan(steering_limit)
    return 1.0 / math.hypot(a, radius - b), 1.0 / math.hypot(a, radius + b)


def undrivable_turn(
    path: PathGeometry, geometry: VehicleGeometry, steering_limit: float, factor: float = 2.0
) -> tuple[int, float, float] | None:
    """Where a path turns far tighter than the vehicle can (``factor`` times), or None.

    Returns (last sample before that turn begins, the turn's radius (m), the tightest
    radius the antenna can drive (m)). Slightly too tight turns are left to the controller,
    which cuts them by a little; a hairpin of a fraction of a metre cannot be driven at all.
    """
    left, right = tightest_turns(geometry, steering_limit)
    curvature = path.curvature
    too_tight = (curvature > factor * left) | (curvature < -factor * right)
    if not np.any(too_tight):
        return None
    first = int(np.argmax(too_tight))
    reachable = (curvature <= left) & (curvature >= -right)
    before = np.nonzero(reachable[:first])[0]
    index = int(before[-1]) if before.size else 0
    stretch = np.abs(curvature[first:])
    end = first + int(np.argmax(~too_tight[first:])) if np.any(~too_tight[first:]) else len(
        curvature)
    radius = 1.0 / float(np.max(stretch[: end - first]))
    reach = 1.0 / (left if curvature[first] > 0 else right)
    return index, radius, reach


def project(
    xy: np.ndarray, s: np.ndarray, point: np.ndarray, first: int, last: int
) -> tuple[float, float, int]:
    """Nearest point to ``point`` on segments ``first .. last-1`` of a polyline.

    Returns (arc length of the foot, distance, segment index). Indices may run past the end
    of a closed path's samples; they are taken modulo the segment count by the caller.
    """
    segments = np.arange(first, last)
    start, end = xy[segments], xy[segments + 1]
    direction = end - start
    length_sq = np.maximum(np.einsum("ij,ij->i", direction, direction), 1e-18)
    fraction = np.clip(np.einsum("ij,ij->i", point - start, direction) / length_sq, 0.0, 1.0)
    foot = start + fraction[:, None] * direction
    distance = np.hypot(*(point - foot).T)
    best = int(np.argmin(distance))
    segment = int(segments[best])
    arc = s[segment] + fraction[best] * (s[segment + 1] - s[segment])
    return float(arc), float(distance[best]), segment


def distance_to_polyline(xy: np.ndarray, points: np.ndarray, chunk: int = 256) -> np.ndarray:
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
