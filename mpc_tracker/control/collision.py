# SPDX-License-Identifier: Apache-2.0
"""Collision checking of the MPC's plan against a costmap: the footprint at each planned pose.

A :class:`Costmap` is an ``nav_msgs/OccupancyGrid`` read once when it arrives: the centres of
its obstacle cells (value at or above ``collision_cost_threshold``; Nav2 writes 100 for lethal,
99 for inscribed, -1 for unknown, which counts as free as in Nav2's footprint checkers). The
footprint is a polygon in the rear-axle frame (``footprint``, or the car's rectangle from
``wheelbase``, the overhangs and ``vehicle_width``). :func:`colliding_poses` tells for each
planned rear-axle pose whether the footprint there covers an obstacle cell: a cell collides
when its centre is inside the polygon or within half a cell diagonal of its edges, so any cell
the footprint touches counts (conservative by at most that half diagonal). Only obstacle
cells near the plan are transformed, so the cost grows with the obstacles near the robot, not
with the costmap's size.

:func:`stop_cap` turns the first colliding pose into a speed bound over time (a
:class:`~mpc_tracker.control.speed_limit.SpeedCap` towards 0) that stops the car before it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.speed_limit import SpeedCap
from mpc_tracker.params import ParameterError, polygon_problem


class CostmapError(ValueError):
    """An OccupancyGrid that describes no costmap (its message says why)."""


@dataclass(frozen=True)
class Costmap:
    """The obstacles of one costmap message, in its frame; lengths in metres."""

    frame_id: str
    stamp: float  # s, the header stamp
    resolution: float  # m per cell
    width: int  # cells along the grid's x
    height: int  # cells along the grid's y
    obstacles: np.ndarray  # (M, 2) centres of the obstacle cells, in frame_id

    @property
    def half_diagonal(self) -> float:
        """Half a cell's diagonal (m): how far from its centre a cell reaches."""
        return self.resolution * math.sqrt(0.5)

    @classmethod
    def from_grid(cls, frame_id: str, stamp: float, resolution: float, width: int,
                  height: int, origin: Sequence[float], data: Any, threshold: int) -> Costmap:
        """Read an OccupancyGrid's fields; CostmapError for one that is no costmap.

        ``origin`` is the grid's (x, y, yaw) (m, rad): the corner of cell (0, 0); ``data``
        the int8 values row by row (row-major, x fastest), -1 unknown.
        """
        resolution = float(resolution)
        if not math.isfinite(resolution) or resolution <= 0.0:
            raise CostmapError(f"costmap resolution {resolution:g} m is not a cell size")
        if width <= 0 or height <= 0:
            raise CostmapError(f"costmap of {width} x {height} cells is empty")
        cells = np.asarray(data, dtype=np.int8).reshape(-1)
        if cells.size != width * height:
            raise CostmapError(f"costmap data has {cells.size} values, not width x height = "
                               f"{width} x {height} = {width * height}")
        x0, y0, yaw = (float(value) for value in origin)
        if not all(map(math.isfinite, (x0, y0, yaw))):
            raise CostmapError(f"costmap origin ({x0:g}, {y0:g}, yaw {yaw:g}) is not finite")
        if not frame_id:
            raise CostmapError("costmap has no frame_id")
        rows, columns = np.divmod(np.flatnonzero(cells >= threshold), width)
        gx, gy = (columns + 0.5) * resolution, (rows + 0.5) * resolution
        cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
        obstacles = np.column_stack((x0 + cos_yaw * gx - sin_yaw * gy,
                                     y0 + sin_yaw * gx + cos_yaw * gy))
        return cls(frame_id, float(stamp), resolution, int(width), int(height), obstacles)


def footprint_polygon(values: Mapping[str, Any]) -> np.ndarray:
    """The footprint (P, 2) (m) in the rear-axle frame, counter-clockwise or as given.

    ``footprint`` when given (checked by the schema, again here for values from elsewhere:
    ParameterError), else the car's rectangle from the axle to the bumpers and its width.
    """
    numbers = [float(value) for value in values.get("footprint", [])]
    problem = polygon_problem(numbers)
    if problem:
        raise ParameterError(f"footprint: {problem}")
    if numbers:
        return np.array(numbers, dtype=float).reshape(-1, 2)
    front = float(values["wheelbase"]) + float(values["vehicle_front_overhang"])
    rear = -float(values["vehicle_rear_overhang"])
    half = 0.5 * float(values["vehicle_width"])
    return np.array([[front, half], [rear, half], [rear, -half], [front, -half]])


def colliding_poses(costmap: Costmap, footprint: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(K,) bool: whether the footprint (P, 2) at each rear-axle pose (K, 3) covers an obstacle.

    Poses are [x (m), y (m), yaw (rad)] in the costmap's frame.
    """
    poses = np.asarray(poses, dtype=float)
    hits = np.zeros(len(poses), dtype=bool)
    obstacles = costmap.obstacles
    if not len(obstacles) or not len(poses):
        return hits
    margin = costmap.half_diagonal
    reach = float(np.max(np.hypot(footprint[:, 0], footprint[:, 1]))) + margin
    low, high = poses[:, :2].min(axis=0) - reach, poses[:, :2].max(axis=0) + reach
    near = obstacles[np.all((obstacles >= low) & (obstacles <= high), axis=1)]
    if not len(near):
        return hits
    dx = near[None, :, 0] - poses[:, None, 0]  # (K, M)
    dy = near[None, :, 1] - poses[:, None, 1]
    pose_index, cell_index = np.nonzero(dx * dx + dy * dy <= reach * reach)
    if not pose_index.size:
        return hits
    yaw = poses[pose_index, 2]
    cos_yaw, sin_yaw = np.cos(yaw), np.sin(yaw)
    ox, oy = dx[pose_index, cell_index], dy[pose_index, cell_index]
    local = np.column_stack((cos_yaw * ox + sin_yaw * oy, -sin_yaw * ox + cos_yaw * oy))
    hit = inside_polygon(local, footprint) | near_edges(local, footprint, margin)
    hits[pose_index[hit]] = True
    return hits


def inside_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """(C,) bool: whether each of ``points`` (C, 2) is inside ``polygon`` (P, 2) (crossings)."""
    start, end = polygon, np.roll(polygon, -1, axis=0)
    px, py = points[:, 0:1], points[:, 1:2]  # (C, 1) against (P,) edges
    straddles = (start[:, 1] > py) != (end[:, 1] > py)
    rise = np.where(straddles, end[:, 1] - start[:, 1], 1.0)
    crossing_x = start[:, 0] + (py - start[:, 1]) * (end[:, 0] - start[:, 0]) / rise
    return (np.count_nonzero(straddles & (px < crossing_x), axis=1) % 2) == 1


def near_edges(points: np.ndarray, polygon: np.ndarray, distance: float) -> np.ndarray:
    """(C,) bool: whether each of ``points`` (C, 2) is within ``distance`` (m) of an edge."""
    start, edge = polygon, np.roll(polygon, -1, axis=0) - polygon  # (P, 2)
    rel_x = points[:, 0:1] - start[:, 0]  # (C, P)
    rel_y = points[:, 1:2] - start[:, 1]
    along = np.clip((rel_x * edge[:, 0] + rel_y * edge[:, 1])
                    / np.einsum("ij,ij->i", edge, edge), 0.0, 1.0)
    gap_x, gap_y = rel_x - along * edge[:, 0], rel_y - along * edge[:, 1]
    return np.any(gap_x * gap_x + gap_y * gap_y <= distance * distance, axis=1)


def path_lengths(poses: np.ndarray) -> np.ndarray:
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
