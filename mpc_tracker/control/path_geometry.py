# SPDX-License-Identifier: Apache-2.0
"""Geometry of an antenna path: cleaning, arc-length resampling, curvature, heading.

A path is a list of GPS-antenna positions. It becomes a :class:`PathGeometry`: points
``(M, 2)`` every ``resolution`` metres of arc length on a cubic spline through the (optionally
smoothed) waypoints, with the tangent angle and curvature of that spline. The vehicle heading
along an antenna path is not the tangent when the antenna sits off the rear axle:
:func:`heading_along` integrates its first-order ODE in the stable direction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, UnivariateSpline

from mpc_tracker.control.model import VehicleGeometry

# Coordinates beyond this (m) are not a position on Earth in any ENU/UTM frame.
COORDINATE_LIMIT_M = 1.0e7
# Consecutive waypoints closer than this (m) are one point.
DUPLICATE_TOLERANCE_M = 1.0e-3
# Travel directions for cusp detection are measured over at least this length (m), so GPS
# noise on densely spaced waypoints does not look like a reversal.
CUSP_SPAN_M = 0.3
# Paths sampled more densely than this (m) get the heading ODE integrated every 0.1 m.
HEADING_STEP_M = 0.025
# A turn sharper than this at one place (rad) is a reversal: forward driving cannot do it.
CUSP_ANGLE = math.radians(120.0)
# Waypoint jitter (m, per coordinate) below which waypoints are taken as they are.
NOISE_THRESHOLD_M = 0.01
# The jitter of a path is estimated from at most this many of its waypoints (bounded work).
NOISE_SAMPLES = 20_000
# Noisy waypoints are smoothed in overlapping blocks of this many, so the work stays linear.
CONDITION_BLOCK = 4000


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
    noise: float = 0.0  # estimated waypoint jitter (m) when the waypoints were conditioned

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
    """Indices of the waypoints kept when consecutive near-duplicates are merged.

    Vectorised: the first waypoint of each ``DUPLICATE_TOLERANCE_M`` bin of cumulative chord
    length is kept (waypoints at least that far apart are all kept, repeats are dropped),
    then kept points that still lie within the tolerance of their predecessor are dropped.
    """
    count = len(xy)
    if count < 2:
        return np.arange(count)
    steps = np.hypot(*np.diff(xy, axis=0).T)
    cumulative = np.concatenate(([0.0], np.cumsum(steps)))
    bins = np.floor(cumulative / DUPLICATE_TOLERANCE_M)
    keep = np.concatenate(([True], (bins[1:] > bins[:-1]) & (steps > 0.0)))
    kept = np.nonzero(keep)[0]
    gaps = np.hypot(*np.diff(xy[kept], axis=0).T)
    close = np.concatenate(([False], gaps < DUPLICATE_TOLERANCE_M))
    return kept[~close]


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


def pose_headings(yaw: np.ndarray) -> np.ndarray:
    """The pose yaws ``(K,)`` (rad) that are headings: NaN for a path without orientations.

    Grid planners (Nav2's NavFn, its default, and Theta*) leave every pose's orientation at
    the identity quaternion (yaw exactly 0) and put the goal's orientation on the last pose
    only. Identity on every pose but the last therefore means "no orientation", not "facing
    +x": all yaws, the last one included (the goal's orientation is no direction of travel),
    are unknown and the geometry says which way the path goes. Read as headings, such a path
    heading more than 90 degrees away from +x looked like one that starts by reversing.
    Planners that give each pose the vehicle's heading (Smac Hybrid-A*, State Lattice; their
    reverse segments face against the travel) keep their yaws; a yaw exactly 0 is a heading
    due +x, so only a path whose poses but the last all face exactly +x is read as unset.
    """
    yaw = np.asarray(yaw, dtype=float)
    if len(yaw) >= 2 and np.all(yaw[:-1] == 0.0):
        return np.full(len(yaw), np.nan)
    return yaw


def find_cusp(xy: np.ndarray, yaw: np.ndarray | None = None) -> int | None:
    """Index of the first waypoint where the path reverses (a cusp), or None.

    Geometric: the direction of travel turns by more than 120 degrees at one waypoint, each
    direction measured over at least 0.3 m. From the poses: a known yaw points backwards
    (more than 90 degrees) against the travel direction, which is how planners mark reverse
    segments. The earlier of the two: a path that starts with a reverse segment facing
    backwards starts by reversing, however it goes on (before, its first geometric cusp won
    and the reverse segment was driven forwards). Yaws that are all equal on a path that
    turns are taken as unset (a publisher that left the identity quaternion) and ignored.
    """
    if len(xy) < 2:
        return None
    found = [index for index in (_geometric_cusp(xy), _backward_pose(xy, yaw))
             if index is not None]
    return min(found) if found else None


def _geometric_cusp(xy: np.ndarray) -> int | None:
    """The first waypoint where the direction of travel turns by more than CUSP_ANGLE."""
    hits = _reversal_hits(xy)
    return int(hits[0]) if hits.size else None


def _reversal_hits(xy: np.ndarray) -> np.ndarray:
    """Indices of the waypoints where the direction of travel turns by more than CUSP_ANGLE."""
    count = len(xy)
    if count <= 2:
        return np.zeros(0, dtype=int)
    cumulative = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    inner = np.arange(1, count - 1)
    back = np.searchsorted(cumulative, cumulative[inner] - CUSP_SPAN_M, side="right") - 1
    ahead = np.searchsorted(cumulative, cumulative[inner] + CUSP_SPAN_M, side="left")
    back, ahead = np.maximum(back, 0), np.minimum(ahead, count - 1)
    incoming, outgoing = xy[inner] - xy[back], xy[ahead] - xy[inner]
    norms = np.hypot(*incoming.T) * np.hypot(*outgoing.T)
    dots = np.einsum("ij,ij->i", incoming, outgoing)
    with np.errstate(invalid="ignore", divide="ignore"):
        reverses = (norms > 0.0) & (dots < math.cos(CUSP_ANGLE) * norms)
    return inner[np.nonzero(reverses)[0]]


def _backward_pose(xy: np.ndarray, yaw: np.ndarray | None) -> int | None:
    """The first waypoint whose known yaw points against its direction of travel."""
    facing = pose_facing(xy, yaw)
    if facing is None:
        return None
    hits = np.nonzero(facing < 0)[0]
    return int(hits[0]) if hits.size else None


def pose_facing(xy: np.ndarray, yaw: np.ndarray | None) -> np.ndarray | None:
    """Per waypoint +1 where its known yaw faces along the travel, -1 against it, 0 unknown.

    The travel at a waypoint is the chord to the next (the last takes the one before).
    None when the path has no headings: no yaws, all NaN (see :func:`pose_headings`), or all
    equal on a path that turns (a publisher that left the identity quaternion).
    """
    if yaw is None or len(xy) < 2:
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
    with np.errstate(invalid="ignore"):
        backwards = np.cos(yaw - travel) < 0.0
    return np.where(known, np.where(backwards, -1, 1), 0)


@dataclass(frozen=True)
class DirectionSegment:
    """A stretch of a path driven in one direction: waypoint indices ``first..last``."""

    first: int  # index of its first waypoint (the previous segment's cusp)
    last: int  # index of its last waypoint (a cusp, or the path's end)
    direction: int  # +1 forward, -1 reverse


def direction_segments(xy: np.ndarray, yaw: np.ndarray | None = None
                       ) -> tuple[DirectionSegment, ...]:
    """The path's direction segments, split where the travel direction flips (at cusps).

    A cusp is where the travel turns by more than CUSP_ANGLE over CUSP_SPAN_M either side
    (the test :func:`find_cusp` uses, so both find the same places); the cusp waypoint is
    the tip of the fold, the one farthest along the travel before it. Each segment's
    direction comes from its poses' yaws when the path has headings (Nav2's Smac
    convention: a reverse segment's poses face against its travel; the majority of the
    segment's known yaws decide), else the first segment is forward and the direction
    alternates at each cusp (a path without orientations that folds back). Where the known
    yaws flip from facing along the travel to against it (or back) farther than CUSP_SPAN_M
    from a geometric cusp, the path is cut too: a fold shorter than the span the geometry
    looks over is still a cusp when the poses say so.
    """
    xy = np.asarray(xy, dtype=float)
    facing = pose_facing(xy, yaw)
    cuts = [0, *_cusps(xy, facing), len(xy) - 1]
    segments = []
    for number, (first, last) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        direction = 1 if number % 2 == 0 else -1
        if facing is not None:
            # The cusp pose belongs to both segments; its yaw is the one before it.
            vote = int(np.sum(facing[first:last])) if last > first else 0
            direction = -1 if vote < 0 else 1 if vote > 0 else direction
        segments.append(DirectionSegment(first, last, direction))
    return tuple(segments)


def _cusps(xy: np.ndarray, facing: np.ndarray | None) -> list[int]:
    """Cusp indices: the geometric tips, and where known yaws flip away from those."""
    tips = _cusp_tips(xy)
    if facing is None:
        return tips
    known = np.flatnonzero(facing)
    flips = known[1:][facing[known[1:]] != facing[known[:-1]]]
    if flips.size == 0:
        return tips
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    far = [int(flip) for flip in flips if 0 < flip < len(xy) - 1
           and (not tips or np.min(np.abs(arc[tips] - arc[flip])) > CUSP_SPAN_M)]
    return sorted(set(tips) | set(far))


def _cusp_tips(xy: np.ndarray) -> list[int]:
    """Indices of every cusp's tip, in order (see :func:`direction_segments`)."""
    hits = _reversal_hits(xy)
    tips: list[int] = []
    if hits.size == 0:
        return tips
    # Waypoints that see the same fold come in runs; each run's tip is its cusp.
    runs = np.split(hits, np.flatnonzero(np.diff(hits) > 1) + 1)
    for run in runs:
        start = int(run[0])
        before = max(start - 1, 0)
        incoming = xy[start] - xy[before]
        along = (xy[run] - xy[start]) @ incoming
        tip = int(run[int(np.argmax(along))])
        if 0 < tip < len(xy) - 1 and (not tips or tip > tips[-1]):
            tips.append(tip)
    return tips


def is_closed(xy: np.ndarray) -> bool:
    """Whether the path ends where it starts (and is long enough to be a loop)."""
    segments = np.hypot(*np.diff(xy, axis=0).T)
    length = float(segments.sum())
    gap = math.hypot(*(xy[-1] - xy[0]))
    if segments.size < 3:
        return False
    # The closing gap is one more waypoint spacing, like those next to it or a typical one.
    spacing = max(1.5 * float(np.median(segments)), 1.5 * max(segments[0], segments[-1]),
                  float(segments.max()))  # unevenly spaced surveys: no gap beyond the widest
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


def waypoint_noise(xy: np.ndarray) -> float:
    """Estimated jitter (m, standard deviation per coordinate) of distinct waypoints.

    Each waypoint is compared with the least-squares parabola (over chord length) through
    its two neighbours on either side, across the local direction of travel; for
    independent jitter sigma that residual has variance ``sigma^2 (1 + sum w_j^2)``, with
    ``w_j`` the parabola's weights of the neighbours at the waypoint. A parabola follows a
    curve's bend: the straight chord between the two nearest neighbours used before missed
    it by the sagitta (3 cm at 0.8 m spacing on a 10 m radius), which read 5 cm of jitter
    as up to 7.5 cm and over-smoothed curves. The median makes it robust to corners.
    """
    count = len(xy)
    if count < 5:
        return 0.0
    u = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
    # At most NOISE_SAMPLES waypoints, spread evenly: a median of more would not change.
    centre = np.unique(np.linspace(2, count - 3, min(count - 4, NOISE_SAMPLES)).astype(int))
    neighbours = centre[:, None] + np.array([-2, -1, 1, 2])
    span = np.maximum(u[centre + 2] - u[centre - 2], 1e-300)
    tau = (u[neighbours] - u[centre][:, None]) / span[:, None]  # within [-1, 1]
    # The parabola's value at tau = 0 is w . y with w_j = [1, tau_j, tau_j^2] (X'X)^-1 e1;
    # the first column of the inverse of the 3x3 moment matrix, by cofactors.
    tau2 = tau * tau
    s1, s2, s3, s4 = (np.sum(power, axis=1) for power in (tau, tau2, tau2 * tau, tau2 * tau2))
    c0, c1, c2 = s2 * s4 - s3**2, s2 * s3 - s1 * s4, s1 * s3 - s2**2
    with np.errstate(all="ignore"):
        determinant = 4.0 * c0 + s1 * c1 + s2 * c2
        weights = (c0[:, None] + c1[:, None] * tau + c2[:, None] * tau2) / determinant[:, None]
        chord = xy[centre + 1] - xy[centre - 1]
        normal = np.stack((-chord[:, 1], chord[:, 0]), axis=1) / np.maximum(
            np.hypot(*chord.T), 1e-300)[:, None]
        # Across the travel direction only: jitter along it is indistinguishable from
        # uneven spacing.
        residual = np.einsum("nd,nd->n", xy[centre] - np.einsum("nj,njd->nd", weights,
                                                                  xy[neighbours]), normal)
        ratio = residual**2 / (1.0 + np.sum(weights**2, axis=1))
    ratio = ratio[np.isfinite(ratio)]
    if ratio.size == 0:
        return 0.0
    # r^2 / (gain sigma^2) is chi-squared with 1 degree of freedom: its median is 0.4549.
    return float(math.sqrt(np.median(ratio) / 0.45494))


def condition_waypoints(
    xy: np.ndarray, closed: bool, threshold: float = NOISE_THRESHOLD_M
) -> tuple[np.ndarray, float]:
    """Smoothed distinct waypoints and the estimated jitter (m), for surveyed paths.

    Below ``threshold`` the waypoints come back unchanged (clean paths are not moved).
    Otherwise each coordinate is a smoothing spline over chord length whose residual
    sum of squares is that of the estimated noise (FITPACK's ``s = n sigma^2``), fitted
    in overlapping blocks so the work grows linearly with the number of waypoints
    (:func:`_smoothing_fit`). A loop is padded with its other end; a waypoint near the
    seam then has two smoothed copies, one a lap apart from the other, which a spline that
    is not periodic puts up to its bias apart (a step of centimetres between the last
    waypoint and the first, a curvature spike of several 1/m). Blending the copies across
    the padding, half and half at the seam, joins the loop smoothly.
    """
    noise = waypoint_noise(xy)
    if noise < threshold or len(xy) < 8:
        return xy, noise
    count = len(xy)
    pad = min(count // 2, 50) if closed else 0
    padded = np.vstack((xy[count - pad :], xy, xy[:pad])) if pad else xy
    u = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(padded, axis=0).T))))
    fitted = _smoothing_fit(u, padded, noise)
    smoothed = fitted[pad : pad + count].copy()
    if pad:
        # Waypoints from the seam: i + 1/2 before the first, count - 1/2 - i after the last.
        head, tail = np.arange(pad), np.arange(count - pad, count)
        own_head = 0.5 + 0.5 * (head + 0.5) / pad
        own_tail = 0.5 + 0.5 * (count - 0.5 - tail) / pad
        smoothed[head] = (own_head[:, None] * fitted[pad + head]
                          + (1.0 - own_head[:, None]) * fitted[pad + head + count])
        smoothed[tail] = (own_tail[:, None] * fitted[pad + tail]
                          + (1.0 - own_tail[:, None]) * fitted[pad + tail - count])
    if not np.all(np.isfinite(smoothed)):
        return xy, noise
    return smoothed, noise


def _smoothing_fit(
    u: np.ndarray, values: np.ndarray, noise: float, overlap: int = 400
) -> np.ndarray:
    """Smoothing splines of ``values`` (N, 2) over ``u`` (N,), residual ``n noise^2``.

    Blocks of ``CONDITION_BLOCK`` waypoints are each fitted with ``overlap`` more on both
    sides and cross-faded over ``overlap / 2`` waypoints around the block's edge (weights
    that ramp linearly and sum to one), so no waypoint sits at a step between two blocks'
    fits (it was a curvature spike of 10-25 times the true one at every block edge), and
    each fit is weighted only ``overlap * 3/4`` waypoints in from its own ends, where a
    smoothing spline is least constrained.
    """
    count = len(u)
    index = np.arange(count)
    total = np.zeros_like(values)
    weight = np.zeros(count)
    half = overlap // 4
    for begin in range(0, count, CONDITION_BLOCK):
        end = min(begin + CONDITION_BLOCK, count)
        low, high = max(begin - overlap, 0), min(end + overlap, count)
        if high - low < 8:
            low = max(high - 8, 0)
        rise = (np.clip((index[low:high] - (begin - half)) / (2.0 * half), 0.0, 1.0)
                if begin > 0 else np.ones(high - low))
        fall = (np.clip(((end + half) - index[low:high]) / (2.0 * half), 0.0, 1.0)
                if end < count else np.ones(high - low))
        share = np.minimum(rise, fall)
        for axis in (0, 1):
            spline = UnivariateSpline(u[low:high], values[low:high, axis], k=3,
                                      s=(high - low) * noise**2)
            total[low:high, axis] += share * spline(u[low:high])
        weight[low:high] += share
    return total / weight[:, None]


def build_geometry(
    xy: np.ndarray,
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


@dataclass(frozen=True)
class Detour:
    """Where a drivable path leaves the given one, and by how much."""

    s: float  # arc length (m) of the given path where its too-tight stretch begins
    x: float  # position (m) there
    y: float
    radius: float  # tightest radius (m) of the given path in that stretch
    deviation: float  # largest distance (m) of the drivable path from the given one


def drivable_path(
    path: PathGeometry,
    geometry: VehicleGeometry,
    steering_limit: float,
    factor: float = 2.0,
    margin: float = 0.95,
) -> tuple[PathGeometry, tuple[Detour, ...]]:
    """The path with every turn far too tight to drive replaced by a drivable fillet.

    A turn is replaced where the antenna curvature exceeds ``factor`` times what the vehicle
    can drive (:func:`tightest_turns`), as :func:`undrivable_turn` finds it; slightly too
    tight turns are left to the controller. The too-tight stretch becomes the circular arc
    of radius ``1 / margin`` times the tightest drivable one that is tangent to the path
    before and after it, as near to the turn as that radius allows: the drivable curve that
    cuts the corner least. A turn without such an arc is left for the reference to stop at.
    Returns the path and one :class:`Detour` per replaced stretch.
    """
    left, right = tightest_turns(geometry, steering_limit)
    curvature = path.curvature
    far = (curvature > factor * left) | (curvature < -factor * right)
    if not np.any(far) or len(path.s) < 4 or path.closed:
        return path, ()
    tight = (curvature > margin * left) | (curvature < -margin * right)
    edges = np.diff(np.concatenate(([0], tight.astype(np.int8), [0])))
    runs = [(int(a), int(b)) for a, b in zip(np.nonzero(edges == 1)[0],
                                             np.nonzero(edges == -1)[0], strict=True)
            if np.any(far[a:b])]
    spacing = path.length / (len(path.s) - 1)
    pieces: list[np.ndarray] = []
    replaced: list[tuple[int, int, float]] = []
    last = 0
    for run_start, run_end in runs:
        if run_start <= last:
            continue
        turn = 1.0 if np.sum(curvature[run_start:run_end]) > 0.0 else -1.0
        radius = 1.0 / (margin * (left if turn > 0 else right))
        fillet = _fillet(path, last, run_start, run_end, radius, turn, spacing)
        if fillet is None:
            continue
        a, b, arc = fillet
        pieces += [path.xy[last:a], arc]
        arc_length = float(np.sum(np.hypot(*np.diff(np.vstack((arc, path.xy[b:b + 1])),
                                                     axis=0).T)))
        replaced.append((run_start, run_end, a, b, arc_length))
        last = b
    if not replaced:
        return path, ()
    pieces.append(path.xy[last:])
    drivable = build_geometry(np.vstack(pieces), spacing, closed=False)
    detours = []
    shift = 0.0  # arc length gained by the detours before
    for run_start, run_end, a, b, arc_length in replaced:
        begin = float(path.s[a]) + shift
        on_arc = (drivable.s >= begin - spacing) & (drivable.s <= begin + arc_length + spacing)
        shift += arc_length - float(path.s[b] - path.s[a])
        deviation = float(np.max(distance_to_polyline(path.xy[a : b + 1],
                                                      drivable.xy[on_arc])))
        x, y = path.xy[run_start]
        detours.append(Detour(float(path.s[run_start]), float(x), float(y),
                              1.0 / float(np.max(np.abs(curvature[run_start:run_end]))),
                              deviation))
    return drivable, tuple(detours)


def _fillet(
    path: PathGeometry, first: int, run_start: int, run_end: int, radius: float, turn: float,
    spacing: float,
) -> tuple[int, int, np.ndarray] | None:
    """Arc of ``radius`` tangent to the path before ``run_start`` and after ``run_end``.

    Among sample pairs (a before, b after) whose tangent circle has the turn's sense, the
    nearest ``a`` to the turn with a circle of at least ``radius``; returns (a, b, arc
    points) or None. The circle through A with heading tA touching B with heading tB has
    ``B - A = turn R (sin tB - sin tA, cos tA - cos tB)``.
    """
    window = int(math.ceil(25.0 * radius / spacing))
    a_index = np.arange(run_start - 1, max(first, run_start - window) - 1, -1)
    b_index = np.arange(run_end, min(len(path.s), run_end + window))
    if a_index.size == 0 or b_index.size < 2:
        return None
    ta, tb = path.tangent[a_index][:, None], path.tangent[b_index][None, :]
    offset = path.xy[b_index][None, :, :] - path.xy[a_index][:, None, :]
    dx, dy = np.sin(tb) - np.sin(ta), np.cos(ta) - np.cos(tb)
    cross = offset[..., 0] * dy - offset[..., 1] * dx
    along = turn * (offset[..., 0] * dx + offset[..., 1] * dy)
    change = (np.sign(cross[:, :-1]) != np.sign(cross[:, 1:])) & (along[:, :-1] > 0.0)
    found = np.any(change, axis=1)
    column = np.argmax(change, axis=1)
    rows = np.arange(len(a_index))
    size = np.hypot(dx, dy)[rows, column]
    with np.errstate(divide="ignore", invalid="ignore"):
        radii = np.hypot(*offset[rows, column].T) / size
    good = found & np.isfinite(radii) & (radii >= radius)
    if not np.any(good):
        return None
    row = int(np.argmax(good))
    a, b = int(a_index[row]), int(b_index[column[row]])
    # The circle tangent at A through B exactly (its heading at B is within a sample's).
    start_t = float(path.tangent[a])
    chord = path.xy[b] - path.xy[a]
    heading = np.array([math.cos(start_t), math.sin(start_t)])
    half = math.atan2(heading[0] * chord[1] - heading[1] * chord[0], float(heading @ chord))
    if turn * half <= 0.0:
        return None
    fitted = float(chord @ chord) / (2.0 * abs(math.sin(half)) * math.hypot(*chord))
    centre = path.xy[a] + turn * fitted * np.array([-math.sin(start_t), math.cos(start_t)])
    count = max(int(math.ceil(fitted * abs(2.0 * half) / spacing)), 2) + 1
    angles = np.linspace(start_t, start_t + 2.0 * half, count)
    arc = centre + turn * fitted * np.stack((np.sin(angles), -np.cos(angles)), axis=1)
    return a, b, arc[:-1]  # B itself follows as the path resumes


def _detours(
    given: PathGeometry, drivable: PathGeometry, too_tight: np.ndarray
) -> tuple[Detour, ...]:
    """One :class:`Detour` per too-tight stretch of ``given`` (runs of ``too_tight``)."""
    edges = np.diff(np.concatenate(([0], too_tight.astype(np.int8), [0])))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    # Stretches closer than a few metres are one detour.
    gap = 5.0
    groups: list[list[int]] = []
    for start, end in zip(starts, ends, strict=True):
        if groups and given.s[start] - given.s[groups[-1][1] - 1] < gap:
            groups[-1][1] = end
        else:
            groups.append([int(start), int(end)])
    detours = []
    for start, end in groups:
        low, high = given.s[start] - 50.0, given.s[end - 1] + 50.0
        window = (drivable.s >= low) & (drivable.s <= high)
        around = (given.s >= low - 50.0) & (given.s <= high + 50.0)
        points = drivable.xy[window]
        deviation = (float(np.max(distance_to_polyline(given.xy[around], points)))
                     if points.size and np.count_nonzero(around) > 1 else 0.0)
        radius = 1.0 / float(np.max(np.abs(given.curvature[start:end])))
        x, y = given.xy[start]
        detours.append(Detour(float(given.s[start]), float(x), float(y), radius, deviation))
    return tuple(detours)


def project(
    xy: np.ndarray, s: np.ndarray, point: np.ndarray, first: int, last: int
) -> tuple[float, float, int]:
    """Nearest point to ``point`` on segments ``first .. last-1`` of a polyline.

    Returns (arc length of the foot, distance, segment index). Indices may run past the end
    of a closed path's samples; they are taken modulo the segment count by the caller.
    """
    segment, fraction, distance = nearest_segment(xy, point, first, last)
    arc = s[segment] + fraction * (s[segment + 1] - s[segment])
    return float(arc), distance, segment


def nearest_segment(xy: np.ndarray, point: np.ndarray, first: int, last: int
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
