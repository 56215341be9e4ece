# SPDX-License-Identifier: Apache-2.0
"""Drivable detours: where an antenna path turns tighter than the car can, a curve it can drive.

A turn tighter than the steering limit allows (or than 1/|a| for an antenna ahead of the
axle) is either followed on a nearby drivable curve (fillets of the tightest radius) or the
path stops before it (``undrivable_turn``); each detour says where and by how much.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_tracker.control.arrays import BoolArray, FloatArray
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_geometry import PathGeometry, build_geometry
from mpc_tracker.control.path_search import distance_to_polyline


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
    pieces: list[FloatArray] = []
    replaced: list[tuple[int, int, int, int, float]] = []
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
) -> tuple[int, int, FloatArray] | None:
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
    given: PathGeometry, drivable: PathGeometry, too_tight: BoolArray
) -> tuple[Detour, ...]:
    """One :class:`Detour` per too-tight stretch of ``given`` (runs of ``too_tight``)."""
    edges = np.diff(np.concatenate(([0], too_tight.astype(np.int8), [0])))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    # Stretches closer than a few metres are one detour.
    gap = 5.0
    groups: list[list[int]] = []
    for run_start, run_end in zip(starts, ends, strict=True):
        if groups and given.s[run_start] - given.s[groups[-1][1] - 1] < gap:
            groups[-1][1] = int(run_end)
        else:
            groups.append([int(run_start), int(run_end)])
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
