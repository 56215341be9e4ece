# SPDX-License-Identifier: Apache-2.0
"""Waypoints as they come: checked, cleaned, split at cusps, their noise measured, smoothed.

A path's poses (a planner's, a survey's, a hand-written CSV) are checked (finite, on Earth,
not all one point), duplicates and outliers found, cusps located (from the poses' headings
when they have them, else from the geometry) and the path split into direction segments,
the surveying noise estimated and, with ``path_smoothing``, smoothed. Then
:mod:`~mpc_tracker.control.path_geometry` resamples what is left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import UnivariateSpline

from mpc_tracker.control.arrays import FloatArray, IntArray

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


def check_waypoints(xy: FloatArray) -> FloatArray:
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


def distinct_points(xy: FloatArray) -> IntArray:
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


def find_outlier(xy: FloatArray, factor: float = 20.0, minimum_m: float = 50.0) -> int | None:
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


def pose_headings(yaw: FloatArray) -> FloatArray:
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


def find_cusp(xy: FloatArray, yaw: FloatArray | None = None) -> int | None:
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


def _geometric_cusp(xy: FloatArray) -> int | None:
    """The first waypoint where the direction of travel turns by more than CUSP_ANGLE."""
    hits = _reversal_hits(xy)
    return int(hits[0]) if hits.size else None


def _reversal_hits(xy: FloatArray) -> IntArray:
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


def _backward_pose(xy: FloatArray, yaw: FloatArray | None) -> int | None:
    """The first waypoint whose known yaw points against its direction of travel."""
    facing = pose_facing(xy, yaw)
    if facing is None:
        return None
    hits = np.nonzero(facing < 0)[0]
    return int(hits[0]) if hits.size else None


def step_facing(steps: FloatArray, yaw: FloatArray) -> IntArray:
    """+1 where each step ``(M, 2)`` (m) moves along its heading ``yaw`` ``(M,)`` (rad), -1 against.

    A step square to its heading, or of no length, counts as along it. The one test of
    which way a car moves; :func:`pose_facing` applies it to a path's waypoints.
    """
    along = steps[:, 0] * np.cos(yaw) + steps[:, 1] * np.sin(yaw)
    return np.where(along >= 0.0, 1, -1)


def pose_facing(xy: FloatArray, yaw: FloatArray | None) -> IntArray | None:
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
    chords = np.diff(xy, axis=0)
    chords = np.vstack((chords, chords[-1:]))
    travel = np.arctan2(chords[:, 1], chords[:, 0])
    turning = np.ptp(np.unwrap(travel)) > math.radians(10.0)
    if turning and np.ptp(yaw[known]) < 1e-9:
        return None
    with np.errstate(invalid="ignore"):
        facing = step_facing(chords, yaw)
    return np.where(known, facing, 0)


@dataclass(frozen=True)
class DirectionSegment:
    """A stretch of a path driven in one direction: waypoint indices ``first..last``."""

    first: int  # index of its first waypoint (the previous segment's cusp)
    last: int  # index of its last waypoint (a cusp, or the path's end)
    direction: int  # +1 forward, -1 reverse


def direction_segments(xy: FloatArray, yaw: FloatArray | None = None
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


def _cusps(xy: FloatArray, facing: IntArray | None) -> list[int]:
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


def _cusp_tips(xy: FloatArray) -> list[int]:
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


def is_closed(xy: FloatArray) -> bool:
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


def smooth_waypoints(xy: FloatArray, bandwidth: float, closed: bool) -> FloatArray:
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


def waypoint_noise(xy: FloatArray) -> float:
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
    xy: FloatArray, closed: bool, threshold: float = NOISE_THRESHOLD_M
) -> tuple[FloatArray, float]:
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
    u: FloatArray, values: FloatArray, noise: float, overlap: int = 400
) -> FloatArray:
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
