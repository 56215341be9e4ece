# SPDX-License-Identifier: Apache-2.0
"""Collision checking of the MPC's plan against a costmap: the footprint at each planned pose.

A :class:`Costmap` is an ``nav_msgs/OccupancyGrid`` read once when it arrives: the centres of
its obstacle cells (value at or above ``collision_cost_threshold``; Nav2 writes 100 for lethal,
99 for inscribed, -1 for unknown, which counts as free as in Nav2's footprint checkers). The
footprint is a polygon in the rear-axle frame (``footprint``, or the car's rectangle from
``wheelbase``, the overhangs and ``vehicle_width``). :func:`colliding_poses` tells for each
planned rear-axle pose whether the footprint there covers an obstacle cell: a cell collides
when its centre is inside the polygon or within half a cell diagonal of its edges, so any cell
the footprint touches counts (conservative by at most that half diagonal; for a convex
footprint, whose edges' half-planes are moved out by it, a little more at its corners). A
summed-area table of the obstacle cells, built once per message, skips the poses whose
footprint box holds none; only the obstacle cells in the other boxes are transformed, so the
cost grows with the obstacles under the plan, not with the costmap's size.

:func:`stop_cap` turns the first colliding pose into a speed bound over time (a
:class:`~mpc_tracker.control.speed_limit.SpeedCap` towards 0) that stops the car before it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mpc_tracker.control.arrays import BoolArray, FloatArray, IntArray
from mpc_tracker.control.speed_limit import SpeedCap
from mpc_tracker.params import ParameterError, polygon_problem


class CostmapError(ValueError):
    """An OccupancyGrid that describes no costmap (its message says why)."""


@dataclass(frozen=True, eq=False)
class Costmap:
    """The obstacle cells of one costmap message, in its frame; lengths in metres."""

    frame_id: str
    stamp: float  # s, the header stamp
    resolution: float  # m per cell
    width: int  # cells along the grid's x
    height: int  # cells along the grid's y
    origin: tuple[float, float, float]  # (x, y, yaw) of cell (0, 0)'s corner
    blocked: BoolArray  # (height, width) bool: the obstacle cells
    # (height + 1, width + 1) obstacle counts of the cells below and left of each corner: a
    # box's count in four look-ups, so poses far from every obstacle cost nothing more.
    counts: NDArray[np.int32]

    @property
    def half_diagonal(self) -> float:
        """Half a cell's diagonal (m): how far from its centre a cell reaches."""
        return self.resolution * math.sqrt(0.5)

    @property
    def obstacles(self) -> FloatArray:
        """(M, 2) centres of the obstacle cells (m), in frame_id."""
        rows, columns = np.nonzero(self.blocked)
        return self.to_frame(columns, rows)

    def to_frame(self, columns: IntArray, rows: IntArray) -> FloatArray:
        """(M, 2) centres (m, frame_id) of the cells at ``columns``, ``rows``."""
        x0, y0, yaw = self.origin
        gx, gy = (columns + 0.5) * self.resolution, (rows + 0.5) * self.resolution
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        return np.column_stack((x0 + cos_yaw * gx - sin_yaw * gy,
                                y0 + sin_yaw * gx + cos_yaw * gy))

    def to_grid(self, points: FloatArray) -> FloatArray:
        """(..., 2) grid coordinates in cells (x along a row) of points (..., 2) (m)."""
        x0, y0, yaw = self.origin
        dx, dy = points[..., 0] - x0, points[..., 1] - y0
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        return np.stack((cos_yaw * dx + sin_yaw * dy, -sin_yaw * dx + cos_yaw * dy),
                        axis=-1) / self.resolution

    @classmethod
    def from_grid(cls, frame_id: str, stamp: float, resolution: float, width: int,
                  height: int, origin: Sequence[float], data: ArrayLike, threshold: int
                  ) -> Costmap:
        """Read an OccupancyGrid's fields; CostmapError for one that is no costmap.

        ``origin`` is the grid's (x, y, yaw) (m, rad): the corner of cell (0, 0); ``data``
        the int8 values row by row (row-major, x fastest), -1 unknown.
        """
        resolution = float(resolution)
        if not math.isfinite(resolution) or resolution <= 0.0:
            raise CostmapError(f"costmap resolution {resolution:g} m is not a cell size")
        if width <= 0 or height <= 0:
            raise CostmapError(f"costmap of {width} x {height} cells is empty")
        cells = grid_cells(data, width, height, "costmap data")
        x0, y0, yaw = (float(value) for value in origin)
        if not all(map(math.isfinite, (x0, y0, yaw))):
            raise CostmapError(f"costmap origin ({x0:g}, {y0:g}, yaw {yaw:g}) is not finite")
        if not frame_id:
            raise CostmapError("costmap has no frame_id")
        blocked = (cells >= threshold).reshape(height, width)
        return cls(frame_id, float(stamp), resolution, int(width), int(height),
                   (x0, y0, yaw), blocked, obstacle_counts(blocked))

    def updated(self, frame_id: str, stamp: float, x: int, y: int, width: int, height: int,
                data: ArrayLike, threshold: int) -> Costmap:
        """This costmap with the cells of an OccupancyGridUpdate replaced; CostmapError if none.

        Nav2's costmap publisher sends the whole grid only when its size or origin changes
        (a rolling window that moved); otherwise it sends the changed window on
        ``<topic>_updates``: ``width`` x ``height`` cells from cell (``x``, ``y``).
        """
        if frame_id.lstrip("/") != self.frame_id.lstrip("/"):
            raise CostmapError(f"costmap update in frame '{frame_id}', the costmap's is "
                               f"'{self.frame_id}'")
        if width < 0 or height < 0 or x < 0 or y < 0 or (
                x + width > self.width or y + height > self.height):
            raise CostmapError(f"costmap update of {width} x {height} cells at ({x}, {y}) lies "
                               f"outside the {self.width} x {self.height} costmap")
        cells = grid_cells(data, width, height, "costmap update")
        blocked = self.blocked.copy()
        blocked[y:y + height, x:x + width] = (cells >= threshold).reshape(height, width)
        return Costmap(self.frame_id, float(stamp), self.resolution, self.width, self.height,
                       self.origin, blocked, obstacle_counts(blocked))


def grid_cells(data: ArrayLike, width: int, height: int, what: str) -> NDArray[np.int8]:
    """The int8 values of a grid or an update, row by row; CostmapError if not width x height."""
    cells = np.asarray(data, dtype=np.int8).reshape(-1)
    if cells.size != width * height:
        raise CostmapError(f"{what} has {cells.size} values, not width x height = "
                           f"{width} x {height} = {width * height}")
    return cells


def obstacle_counts(blocked: BoolArray) -> NDArray[np.int32]:
    """(height + 1, width + 1) counts of the obstacle cells below and left of each corner."""
    height, width = blocked.shape
    counts = np.zeros((height + 1, width + 1), dtype=np.int32)
    np.cumsum(np.cumsum(blocked, axis=0, dtype=np.int32), axis=1, out=counts[1:, 1:])
    return counts


def footprint_polygon(values: Mapping[str, Any]) -> FloatArray:
    """The footprint (P, 2) (m) in the rear-axle frame, counter-clockwise or as given.

    ``footprint`` when given (checked by the schema, again here for values from elsewhere:
    ParameterError), else the car's rectangle from the axle to the bumpers and its width.
    """
    numbers = [float(value) for value in values["footprint"]]
    problem = polygon_problem(numbers)
    if problem:
        raise ParameterError(f"footprint: {problem}")
    if numbers:
        return np.array(numbers, dtype=float).reshape(-1, 2)
    front = float(values["wheelbase"]) + float(values["vehicle_front_overhang"])
    rear = -float(values["vehicle_rear_overhang"])
    half = 0.5 * float(values["vehicle_width"])
    return np.array([[front, half], [rear, half], [rear, -half], [front, -half]])


def colliding_poses(costmap: Costmap, footprint: FloatArray, poses: FloatArray) -> BoolArray:
    """(K,) bool: whether the footprint (P, 2) at each rear-axle pose (K, 3) covers an obstacle.

    Poses are [x (m), y (m), yaw (rad)] in the costmap's frame. Each pose's footprint box
    (in cells, a cell wider) is counted in :attr:`Costmap.counts`; the obstacle cells in the
    boxes that hold any are tested against the footprint at those poses, all in one array.
    A convex footprint is tested by its edges' half-planes moved out by half a cell diagonal
    (a few multiplications per cell and pose), any other one by crossings and distances.
    """
    poses = np.asarray(poses, dtype=float)
    hits = np.zeros(len(poses), dtype=bool)
    if not len(poses) or plan_box_clear(costmap, footprint, poses):
        return hits
    cos_yaw, sin_yaw = np.cos(poses[:, 2]), np.sin(poses[:, 2])  # (K,)
    corners = np.stack(
        (poses[:, 0:1] + cos_yaw[:, None] * footprint[:, 0] - sin_yaw[:, None] * footprint[:, 1],
         poses[:, 1:2] + sin_yaw[:, None] * footprint[:, 0] + cos_yaw[:, None] * footprint[:, 1]),
        axis=-1)  # (K, P, 2) in the costmap's frame
    cells = costmap.to_grid(corners)
    low = np.clip(np.floor(cells.min(axis=1)).astype(int) - 1, 0, None)  # (K, 2) x, y
    high = np.floor(cells.max(axis=1)).astype(int) + 2  # exclusive
    high[:, 0] = np.minimum(high[:, 0], costmap.width)
    high[:, 1] = np.minimum(high[:, 1], costmap.height)
    low = np.minimum(low, high)
    counts = costmap.counts
    inside = (counts[high[:, 1], high[:, 0]] - counts[low[:, 1], high[:, 0]]
              - counts[high[:, 1], low[:, 0]] + counts[low[:, 1], low[:, 0]])
    near = np.flatnonzero(inside > 0)
    if not near.size:
        return hits
    (x0, y0), (x1, y1) = low[near].min(axis=0), high[near].max(axis=0)
    rows, columns = np.nonzero(costmap.blocked[y0:y1, x0:x1])  # cells of the boxes' union
    centres = costmap.to_frame(columns + x0, rows + y0)  # (M, 2)
    margin = costmap.half_diagonal
    planes = half_planes(footprint)
    if planes is not None:
        # The edges' lines at each pose, in the costmap's frame: one product for all cells.
        normals, offsets = planes
        cos_k, sin_k = cos_yaw[near, None], sin_yaw[near, None]  # (Kn, 1)
        world = np.stack((cos_k * normals[:, 0] - sin_k * normals[:, 1],
                          sin_k * normals[:, 0] + cos_k * normals[:, 1]), axis=-1)  # (Kn, P, 2)
        limits = offsets + margin + np.einsum("kpi,ki->kp", world, poses[near, :2])
        reach = centres @ world.reshape(-1, 2).T  # (M, Kn P)
        covered = np.all((reach <= limits.ravel()).reshape(len(centres), len(near), -1),
                         axis=2).T  # (Kn, M)
    else:
        ox = centres[None, :, 0] - poses[near, 0:1]  # (Kn, M)
        oy = centres[None, :, 1] - poses[near, 1:2]
        cos_k, sin_k = cos_yaw[near, None], sin_yaw[near, None]
        local = np.column_stack(((cos_k * ox + sin_k * oy).ravel(),
                                 (-sin_k * ox + cos_k * oy).ravel()))
        covered = (inside_polygon(local, footprint)
                   | near_edges(local, footprint, margin)).reshape(ox.shape)
    hits[near] = np.any(covered, axis=1)
    return hits


def plan_box_clear(costmap: Costmap, footprint: FloatArray, poses: FloatArray) -> bool:
    """Whether the box holding every pose's footprint, whatever its yaw, has no obstacle cell.

    The usual case, a plan far from every obstacle, in one count: the poses' cells widened
    by the footprint's reach from the rear axle and one cell. Less than half the cost of the
    check's per-pose boxes (``benchmarks/collision.py``), which run only when this box holds any.
    """
    cells = costmap.to_grid(poses[:, :2])
    reach = math.sqrt(float(np.max(np.einsum("ij,ij->i", footprint, footprint)))) / (
        costmap.resolution) + 1.0
    (x_min, y_min), (x_max, y_max) = cells.min(axis=0), cells.max(axis=0)
    width, height = costmap.width, costmap.height
    low_x = min(max(math.floor(x_min - reach), 0), width)
    low_y = min(max(math.floor(y_min - reach), 0), height)
    high_x = min(max(math.floor(x_max + reach) + 1, low_x), width)
    high_y = min(max(math.floor(y_max + reach) + 1, low_y), height)
    counts = costmap.counts
    return bool(counts[high_y, high_x] - counts[low_y, high_x] - counts[high_y, low_x]
                + counts[low_y, low_x] == 0)


def half_planes(polygon: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """(outward unit normals (P, 2), offsets (P,)) of a convex ``polygon``; None if not convex.

    A point p is inside when ``normals @ p <= offsets`` for every edge.
    """
    edges = np.roll(polygon, -1, axis=0) - polygon
    turns = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(
        edges, -1, axis=0)[:, 0]
    if not (np.all(turns >= 0.0) or np.all(turns <= 0.0)):
        return None
    sign = 1.0 if turns.sum() > 0.0 else -1.0  # counter-clockwise: outward is to the right
    normals = sign * np.column_stack((edges[:, 1], -edges[:, 0]))
    normals /= np.hypot(normals[:, 0], normals[:, 1])[:, None]
    return normals, np.einsum("ij,ij->i", normals, polygon)


def inside_polygon(points: FloatArray, polygon: FloatArray) -> BoolArray:
    """(C,) bool: whether each of ``points`` (C, 2) is inside ``polygon`` (P, 2) (crossings)."""
    start, end = polygon, np.roll(polygon, -1, axis=0)
    px, py = points[:, 0:1], points[:, 1:2]  # (C, 1) against (P,) edges
    straddles = (start[:, 1] > py) != (end[:, 1] > py)
    rise = np.where(straddles, end[:, 1] - start[:, 1], 1.0)
    crossing_x = start[:, 0] + (py - start[:, 1]) * (end[:, 0] - start[:, 0]) / rise
    inside: BoolArray = (np.count_nonzero(straddles & (px < crossing_x), axis=1) % 2) == 1
    return inside


def near_edges(points: FloatArray, polygon: FloatArray, distance: float) -> BoolArray:
    """(C,) bool: whether each of ``points`` (C, 2) is within ``distance`` (m) of an edge."""
    start, edge = polygon, np.roll(polygon, -1, axis=0) - polygon  # (P, 2)
    rel_x = points[:, 0:1] - start[:, 0]  # (C, P)
    rel_y = points[:, 1:2] - start[:, 1]
    along = np.clip((rel_x * edge[:, 0] + rel_y * edge[:, 1])
                    / np.einsum("ij,ij->i", edge, edge), 0.0, 1.0)
    gap_x, gap_y = rel_x - along * edge[:, 0], rel_y - along * edge[:, 1]
    near: BoolArray = np.any(gap_x * gap_x + gap_y * gap_y <= distance * distance, axis=1)
    return near


def path_lengths(poses: FloatArray) -> FloatArray:
    """(K,) distance (m) along the poses' positions (K, >=2) from the first."""
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    return np.concatenate(([0.0], np.cumsum(steps)))


@dataclass(frozen=True)
class Brake:
    """How the car stops before an obstacle: the cap and whether it stops in time."""

    cap: SpeedCap  # the speed bound over time, down to 0
    deceleration: float  # m/s^2 it brakes at
    overshoot: float  # m it would travel past the stop point at the hard limit (0: none)


def stop_cap(distance: float, time: float, speed: float, deceleration: float,
             hard_limit: float) -> Brake:
    """A speed bound from ``time`` (s) that stops a car at ``speed`` (m/s) within ``distance`` (m).

    Braking at ``deceleration`` (m/s^2, the path's) when that suffices, harder up to
    ``hard_limit`` when it must; a bound whose integral over time is ``distance``, so the
    distance driven under it is at most that. When even ``hard_limit`` cannot stop in time
    (an obstacle that appeared late), it brakes at once at ``hard_limit`` and says by how much
    it overshoots.
    """
    distance = max(float(distance), 0.0)
    speed = max(float(speed), 0.0)
    if distance <= 0.0:
        overshoot = speed * speed / (2.0 * hard_limit)
        return Brake(SpeedCap(0.0, time, speed, hard_limit) if speed > 0.0 else SpeedCap(0.0),
                     hard_limit, overshoot)
    needed = speed * speed / (2.0 * distance)
    if needed > hard_limit:
        overshoot = speed * speed / (2.0 * hard_limit) - distance
        return Brake(SpeedCap(0.0, time, speed, hard_limit), hard_limit, overshoot)
    rate = min(max(deceleration, needed), hard_limit)
    return Brake(SpeedCap(0.0, time, math.sqrt(2.0 * rate * distance), rate), rate, 0.0)


def remaining_distance(cap: SpeedCap, time: float) -> float:
    """How far (m) a car may still drive from ``time`` (s) under a stop cap (toward 0)."""
    speed = cap.at(time)
    if math.isinf(speed):
        return math.inf
    return speed * speed / (2.0 * cap.rate) if speed > 0.0 else 0.0
