# SPDX-License-Identifier: Apache-2.0
"""A parallel-parking path planned with OMPL's Reeds–Shepp curves, not drawn by hand.

The scene: a straight road along +x with the curb at y = 0, two parked cars along it and a gap
of ``gap_lengths`` car lengths between them (the car's own length from its footprint). The car
comes along the lane, drives forward past the gap to a waypoint beside the car ahead, and backs
into the gap: each leg is OMPL's shortest Reeds–Shepp path (``ReedsSheppStateSpace``, the
curves Smac Hybrid-A*'s analytic expansion and most car parking planners use) at the car's
turning radius with a margin. The waypoint (the cusp) is searched over a grid of positions and
headings beside the parked cars; the manoeuvre with the fewest cusps, then the shortest reverse
leg, whose footprints stay clear of both cars, the curb and the road's far edge wins: the
planner's part of the job, with the collision check of ``control/collision.py`` on a grid of
the scene.

Reeds–Shepp curves jump in curvature where an arc meets a line or another arc: the rear axle
can follow that only by turning the wheels at once, and the antenna ahead of it would trace a
kink. So the planned curves become moves (arc or line, in each direction) that the vehicle
then drives with its steering ramped over ``manoeuvres.STEERING_RAMP_M`` within a direction
and turned at rest at the cusps: the path it traces is the one sent, and it is checked for
collisions again, as driven. The poses are the antenna's, with the vehicle heading as
orientation (Smac's convention: the reverse leg's poses face against the travel), which is
what the controller gets from a car planner on ``reference_path`` or in a FollowPath goal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.collision import Costmap, colliding_poses, footprint_polygon
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_waypoints import step_facing
from mpc_tracker.control.reference import PathError
from mpc_tracker.sim.manoeuvres import STEERING_RAMP_M, Move, manoeuvre_poses

ROAD_WIDTH = 7.0  # m, curb to the far edge
# Car lengths of the gap: the shortest this planner parks the default car in. One forward
# and one reverse Reeds–Shepp leg at TURN_MARGIN, driven with ramped steering, clear no gap
# of 2 car lengths; a 1.5-length gap takes a back-and-forth search (Hybrid-A*), not this.
GAP_LENGTHS = 2.25
CURB_CLEARANCE = 0.2  # m between the curb and a parked car's side
TURN_MARGIN = 0.7  # of the steering limit's curvature: room for the MPC and for the ramps
PLANNED_STEERING_LIMIT = 0.52  # rad, about 30 degrees: the default car's steering_limit
GRID_RESOLUTION = 0.05  # m, cells of the scene's collision grid
WAYPOINT_STEP = 0.5  # m between waypoints tried along and across the lane
WAYPOINT_YAWS = (0.0, 0.2, 0.4, 0.6)  # rad: headings of the waypoints tried, in turn
MAX_CUSPS = 3  # a manoeuvre with more is no parking a driver would do
MOVE_STEERING_TOLERANCE = 0.02  # rad: steps closer than this in steering are one move
SPACING = 0.05  # m of rear-axle travel between the path's poses


class ParkingError(PathError):
    """No collision-free manoeuvre into the gap (its message says what was tried)."""


@dataclass(frozen=True)
class ParkingScene:
    """Where the parked cars and the gap are (m, rear-axle frame poses [x, y, yaw])."""

    car_length: float  # m, rear bumper to front bumper
    car_width: float  # m
    gap_length: float  # m, between the two parked cars
    goal: np.ndarray  # (3,) the rear axle parked in the gap's middle, heading +x
    # (3,) the rear axle in the lane's middle, behind the gap, heading +x: where the approach
    # begins (the plan drives it at its waypoint's offset from the curb)
    start: np.ndarray
    obstacles: tuple[tuple[float, float, float, float], ...]  # (x0, y0, x1, y1) boxes


def parking_scene(footprint: np.ndarray, gap_lengths: float = GAP_LENGTHS,
                  approach: float = 12.0) -> ParkingScene:
    """The scene for a car of ``footprint`` (P, 2) (m, rear-axle frame, x ahead).

    The gap is ``gap_lengths`` car lengths long; the car starts ``approach`` m (rear axle)
    behind the gap's start, in the middle of the lane beside the parked cars.
    """
    rear, front = float(footprint[:, 0].min()), float(footprint[:, 0].max())
    width = float(footprint[:, 1].max() - footprint[:, 1].min())
    length = front - rear
    gap = gap_lengths * length
    parked_y = CURB_CLEARANCE + 0.5 * width  # centre line of the parked cars
    lane_y = 0.5 * (CURB_CLEARANCE + width + ROAD_WIDTH)  # middle of the free lane
    # The gap is measured car to car: from x = 0 to x = gap.
    behind = (-length, CURB_CLEARANCE, 0.0, CURB_CLEARANCE + width)
    ahead = (gap, CURB_CLEARANCE, gap + length, CURB_CLEARANCE + width)
    # Parked in the gap's middle: the body centred in it, the rear axle |rear| ahead of the
    # body's back.
    goal = np.array([0.5 * (gap - length) - rear, parked_y, 0.0])
    start = np.array([-approach, lane_y, 0.0])
    return ParkingScene(length, width, gap, goal, start, (behind, ahead))


def scene_costmap(scene: ParkingScene) -> Costmap:
    """The scene as a costmap: both cars, everything beyond the curb and the road's far edge."""
    x0, x1 = float(scene.start[0]) - 10.0, scene.gap_length + scene.car_length + 20.0
    y0, y1 = -2.0, ROAD_WIDTH + 2.0
    width = int(math.ceil((x1 - x0) / GRID_RESOLUTION))
    height = int(math.ceil((y1 - y0) / GRID_RESOLUTION))
    centres_x = x0 + (np.arange(width) + 0.5) * GRID_RESOLUTION
    centres_y = y0 + (np.arange(height) + 0.5) * GRID_RESOLUTION
    x, y = np.meshgrid(centres_x, centres_y)
    blocked = (y < 0.0) | (y > ROAD_WIDTH)
    for bx0, by0, bx1, by1 in scene.obstacles:
        blocked |= (x >= bx0) & (x <= bx1) & (y >= by0) & (y <= by1)
    # Only the obstacles' rims (two cells): a footprint moving in 5 cm steps from outside
    # meets a rim before any inside cell, and the check's cost grows with the cells it meets.
    inner = blocked.copy()
    for _ in range(2):
        inner[1:-1, 1:-1] &= (inner[:-2, 1:-1] & inner[2:, 1:-1] & inner[1:-1, :-2]
                              & inner[1:-1, 2:])
    data = np.where(blocked & ~inner, 100, 0).astype(np.int8)
    return Costmap.from_grid("map", 0.0, GRID_RESOLUTION, width, height, (x0, y0, 0.0),
                             data.ravel(), 100)


def turning_radius(geometry: VehicleGeometry, steering_limit: float) -> float:
    """The rear axle's turning radius (m) the plan uses: the limit's, with TURN_MARGIN.

    A limit above PLANNED_STEERING_LIMIT counts as that: CommonRoad's vehicle 2 lists 1.066
    rad, its wheels' mechanical stop; curves that tight, with the steering ramped over
    STEERING_RAMP_M, swing the antenna through turns the path check rightly refuses.
    """
    limit = min(steering_limit, PLANNED_STEERING_LIMIT)
    return geometry.wheelbase / (TURN_MARGIN * math.tan(limit))


def reeds_shepp_leg(start: np.ndarray, goal: np.ndarray, radius: float,
                    spacing: float = SPACING) -> np.ndarray:
    """OMPL's shortest Reeds–Shepp path from ``start`` to ``goal`` (rear axle [x, y, yaw]).

    Rear-axle poses every ``spacing`` m (about), ``start`` and ``goal`` included.
    """
    from ompl import base as ob  # the optional planner library (requirements.txt)

    space = ob.ReedsSheppStateSpace(radius)
    begin, end, state = space.allocState(), space.allocState(), space.allocState()
    for target, pose in ((begin, start), (end, goal)):
        target.setX(float(pose[0]))
        target.setY(float(pose[1]))
        target.setYaw(float(pose[2]))
    length = space.distance(begin, end)  # m: OMPL scales the unit-radius length by radius
    count = max(int(math.ceil(length / spacing)), 1)
    poses = np.empty((count + 1, 3))
    for k in range(count + 1):
        space.interpolate(begin, end, k / count, state)
        poses[k] = state.getX(), state.getY(), state.getYaw()
    return poses


def drive_curves(curves: np.ndarray, geometry: VehicleGeometry, start: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(antenna, rear axle) poses (K, 3) of the vehicle driving ``curves``' moves.

    From ``start`` (rear axle), its steering ramped as :func:`manoeuvre_poses` ramps it.
    """
    moves = curve_moves(curves, geometry.wheelbase)
    antenna = manoeuvre_poses(moves, geometry, heading=float(start[2]), spacing=SPACING)
    antenna[:, :2] += start[:2]  # the moves begin with the rear axle at the origin
    rear_x, rear_y = geometry.rear_axle(antenna[:, 0], antenna[:, 1], antenna[:, 2])
    return antenna, np.column_stack((rear_x, rear_y, antenna[:, 2]))


def curve_moves(poses: np.ndarray, wheelbase: float) -> list[Move]:
    """The arcs and lines of a Reeds–Shepp path's rear-axle poses, as moves (Move).

    Each step's direction and curvature (heading change per metre, signed by the travel);
    consecutive steps of one direction and nearly one curvature are one move, whose
    steering is the curvature's (atan(L kappa)).
    """
    steps = np.diff(poses[:, :2], axis=0)
    lengths = np.hypot(steps[:, 0], steps[:, 1])
    directions = travel_directions(poses)
    turns = np.angle(np.exp(1j * np.diff(poses[:, 2])))
    curvatures = directions * turns / np.maximum(lengths, 1e-12)
    moves: list[Move] = []
    for length, direction, curvature in zip(lengths, directions, curvatures, strict=True):
        steering = math.atan(wheelbase * curvature)
        last = moves[-1] if moves else None
        if last is not None and last.direction == direction and abs(
                last.steering - steering) < MOVE_STEERING_TOLERANCE:
            moves[-1] = Move(last.distance + float(length), last.steering, last.direction)
        else:
            moves.append(Move(float(length), steering, int(direction)))
    # A step that straddles a junction has a curvature between its neighbours': its length
    # goes to the move before it.
    merged: list[Move] = []
    for move in moves:
        if merged and move.direction == merged[-1].direction and move.distance < 2.5 * SPACING:
            last = merged[-1]
            merged[-1] = Move(last.distance + move.distance, last.steering, last.direction)
        else:
            merged.append(move)
    # The steering ramps over STEERING_RAMP_M from the start of each move; centred on the
    # curves' junction instead, the turn lost before it is made up after it, so the driven
    # path keeps the curves' headings (and nearly their positions).
    half = 0.5 * STEERING_RAMP_M
    for index in range(len(merged) - 1):
        here, after = merged[index], merged[index + 1]
        if here.direction != after.direction:
            continue  # a cusp: the steering turns at rest
        shift = min(half, 0.5 * here.distance)
        merged[index] = Move(here.distance - shift, here.steering, here.direction)
        merged[index + 1] = Move(after.distance + shift, after.steering, after.direction)
    return [move for move in merged if move.distance > 1e-6]


def travel_directions(poses: np.ndarray) -> np.ndarray:
    """(K - 1,) +1 where a step of the poses ``(K, 3)`` moves along the heading, -1 against it."""
    return step_facing(np.diff(poses[:, :2], axis=0), poses[:-1, 2])


@dataclass(frozen=True)
class ParkingPlan:
    """A planned manoeuvre into the gap."""

    scene: ParkingScene
    rear_axle: np.ndarray  # (K, 3) rear-axle poses, vehicle heading
    antenna: np.ndarray  # (K, 3) antenna poses, vehicle heading: the path to send
    waypoint: np.ndarray  # (3,) the cusp
    radius: float  # m, rear-axle turning radius of the curves
    waypoints_tried: int


def plan_parallel_parking(geometry: VehicleGeometry, footprint: np.ndarray,
                          steering_limit: float, gap_lengths: float = GAP_LENGTHS
                          ) -> ParkingPlan:
    """Forward along the lane to a waypoint, then back into the gap.

    The waypoints tried: headings WAYPOINT_YAWS (straight first, then angled toward the
    curb as a driver noses in), from the lane's middle toward the parked cars, along the lane
    from two car lengths before the gap's end to two past it. The first heading with any
    clear manoeuvre wins; among its waypoints the fewest cusps, then the shortest path.
    ParkingError when none is clear (a gap too short for the turning radius).
    """
    scene = parking_scene(footprint, gap_lengths)
    costmap = scene_costmap(scene)
    radius = turning_radius(geometry, steering_limit)
    lane_y = float(scene.start[1])
    lowest = CURB_CLEARANCE + scene.car_width + 0.3  # m: a waypoint beside the parked cars
    tried, best = 0, None
    end = scene.gap_length
    for yaw in WAYPOINT_YAWS:
        for y in np.arange(lane_y, lowest - 1e-9, -WAYPOINT_STEP):
            for x in np.arange(end - 2.0 * scene.car_length, end + 2.0 * scene.car_length,
                               WAYPOINT_STEP):
                waypoint = np.array([x, y, yaw])
                if colliding_poses(costmap, footprint, waypoint[None])[0]:
                    continue
                tried += 1
                backward = reeds_shepp_leg(waypoint, scene.goal, radius)
                directions = travel_directions(backward)
                cusps = 1 + int(np.count_nonzero(np.diff(directions)))
                if directions[0] > 0 or cusps > MAX_CUSPS or (
                        best is not None and (cusps, len(backward)) >= best[0]):
                    continue
                if colliding_poses(costmap, footprint, backward).any():
                    continue
                # Along the lane at the waypoint's offset from the curb, up to it.
                start = np.array([scene.start[0], y, 0.0])
                forward = reeds_shepp_leg(start, waypoint, radius)
                if np.any(travel_directions(forward) < 0) or colliding_poses(
                        costmap, footprint, forward).any():
                    continue
                driven = drive_curves(np.vstack((forward, backward[1:])), geometry, start)
                if colliding_poses(costmap, footprint, driven[1]).any():
                    continue  # the curves are clear, the car driving them is not
                best = ((cusps, len(backward)), waypoint, driven)
        if best is not None:
            break
    if best is None:
        raise ParkingError(
            f"no collision-free parallel parking into a {scene.gap_length:.2f} m gap "
            f"({gap_lengths:g} car lengths of {scene.car_length:.2f} m) at a {radius:.2f} m "
            f"turning radius: tried {tried} waypoints")
    _, waypoint, (antenna, rear_axle) = best
    return ParkingPlan(scene, rear_axle, antenna, waypoint, radius, tried)


def parking_poses(values: Mapping[str, Any]) -> np.ndarray:
    """Antenna poses (K, 3) of the parallel parking of ``values``' car (resolved values).

    Raises:
        ParkingError: no clear manoeuvre for this car (a PathError, as a refused path).
    """
    plan = plan_parallel_parking(VehicleGeometry.from_parameters(values),
                                 footprint_polygon(values), float(values["steering_limit"]))
    return plan.antenna
