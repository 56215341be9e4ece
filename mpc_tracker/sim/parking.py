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

A gap too short for one reverse leg (the default car needs 2.25 car lengths for it) is parked
as drivers park in one: back in, then forward and back within the gap. That shuffle is planned
backwards, as leaving the gap is (:func:`shuffle_out`): from the parked pose straight back to
the car behind, forward steered out to the car ahead, back steered in, ... each move as far as
the body keeps GAP_CLEARANCE (a stop margin more at a cusp); the reverse leg then ends
where the first k of those moves end, for k = 0, 1, ... until a manoeuvre is clear. Every
step is a fixed search over a grid, so the same scene gives the same path (no random
sampling); the 1.5-car-length gap of issue 21 takes 3-7 s to plan on this shared machine.

Reeds–Shepp curves jump in curvature where an arc meets a line or another arc: the rear axle
can follow that only by turning the wheels at once, and the antenna ahead of it would trace a
kink. So the planned curves become moves (arc or line, in each direction) that the vehicle
then drives with its steering ramped over ``manoeuvres.STEERING_RAMP_M`` within a direction
and turned at rest at the cusps: the path it traces is the one sent, and it is checked for
collisions again, as driven, and by the controller's own path preparation (a move shorter
than the ramp hands over before its steering arrives: a step the antenna would trace as a
turn too tight to drive). The poses are the antenna's, with the vehicle heading as
orientation (Smac's convention: the reverse leg's poses face against the travel), which is
what the controller gets from a car planner on ``reference_path`` or in a FollowPath goal.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.collision import (
    Costmap,
    colliding_poses,
    footprint_polygon,
    half_planes,
)
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_waypoints import step_facing
from mpc_tracker.control.reference import PathError, path_reference
from mpc_tracker.params import resolve
from mpc_tracker.sim.manoeuvres import STEERING_RAMP_M, Move, manoeuvre_poses

ROAD_WIDTH = 7.0  # m, curb to the far edge
# Car lengths of the gap of the parallel_parking scenario: one forward and one reverse
# Reeds–Shepp leg at TURN_MARGIN, driven with ramped steering, park the default car in it.
GAP_LENGTHS = 2.25
# The tight_parking scenario's gap (issue 21): the car backs in, then shuffles forward and
# back within the gap (several cusps) until it is parallel to the curb.
TIGHT_GAP_LENGTHS = 1.5
# The manoeuvre scenarios (sim/manoeuvres.py) planned here, and their gaps in car lengths.
SCENARIO_GAPS = {"parallel_parking": GAP_LENGTHS, "tight_parking": TIGHT_GAP_LENGTHS}
CURB_CLEARANCE = 0.2  # m between the curb and a parked car's side
TURN_MARGIN = 0.7  # of the steering limit's curvature: room for the MPC and for the ramps
PLANNED_STEERING_LIMIT = 0.52  # rad, about 30 degrees: the default car's steering_limit
GRID_RESOLUTION = 0.05  # m, cells of the scene's collision grid
WAYPOINT_STEP = 0.5  # m between waypoints tried along and across the lane
WAYPOINT_YAWS = (0.0, 0.2, 0.4, 0.6)  # rad: headings of the waypoints tried, in turn
MAX_CUSPS = 3  # of the reverse leg: one with more is no parking a driver would do
# The shuffle in the gap: arcs at GAP_TURN_MARGIN of the steering limit's curvature, begun
# at rest after a cusp (all but the first, which continues the reverse leg), so no ramp
# bends them: at a walking pace in the gap the MPC needs less room than on the lane's curves.
GAP_TURN_MARGIN = 0.9
GAP_CLEARANCE = 0.05  # m the shuffle keeps the body from the cars and the curb
DRIVEN_GAP_CLEARANCE = 0.02  # m of it the shuffle keeps as driven, after the leg's ramp
# m more a move in the gap stops short of its first contact at a cusp, the largest first that
# leaves a manoeuvre: a car with a slow speed loop rolls up to about 5 cm past the cusp
# (0.3-0.47 s in the plant family), and the controller takes a cusp as reached within
# cusp_tolerance (0.1 m by default). The default car's 1.5-length gap leaves only 5 cm.
SHUFFLE_STOP_MARGINS = (0.15, 0.1, 0.05)
MIN_SHUFFLE_M = 0.5  # m: a shorter move is jitter to the controller (segments >= 0.3 m)
MAX_SHUFFLES = 6  # moves in the gap after the reverse leg
SHUFFLE_STEP = 0.02  # m of rear-axle travel between the shuffle's checked poses
MOVE_STEERING_TOLERANCE = 0.02  # rad: steps closer than this in steering are one move
SPACING = 0.05  # m of rear-axle travel between the path's poses
COARSE_STRIDE = 6  # poses: a leg's check looks at every 6th (0.3 m apart) first


class ParkingError(PathError):
    """No collision-free manoeuvre into the gap (its message says what was tried)."""


@dataclass(frozen=True)
class ParkingScene:
    """Where the parked cars and the gap are (m, rear-axle frame poses [x, y, yaw])."""

    car_length: float  # m, rear bumper to front bumper
    car_width: float  # m
    gap_length: float  # m, between the two parked cars
    goal: FloatArray  # (3,) the rear axle parked in the gap's middle, heading +x
    # (3,) the rear axle in the lane's middle, behind the gap, heading +x: where the approach
    # begins (the plan drives it at its waypoint's offset from the curb)
    start: FloatArray
    obstacles: tuple[tuple[float, float, float, float], ...]  # (x0, y0, x1, y1) boxes


def parking_scene(footprint: FloatArray, gap_lengths: float = GAP_LENGTHS,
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


def turning_radius(geometry: VehicleGeometry, steering_limit: float,
                   margin: float = TURN_MARGIN) -> float:
    """The rear axle's turning radius (m) the plan uses: the limit's, with ``margin``.

    A limit above PLANNED_STEERING_LIMIT counts as that: CommonRoad's vehicle 2 lists 1.066
    rad, its wheels' mechanical stop; curves that tight, with the steering ramped over
    STEERING_RAMP_M, swing the antenna through turns the path check rightly refuses.
    """
    limit = min(steering_limit, PLANNED_STEERING_LIMIT)
    return geometry.wheelbase / (margin * math.tan(limit))


def _reeds_shepp(start: FloatArray, goal: FloatArray, radius: float, spacing: float
                 ) -> tuple[Any, Any, Any, int]:
    """OMPL's space, the two states and the number of steps (``spacing`` m) between them."""
    from ompl import base as ob  # the optional planner library (requirements.txt)

    space = ob.ReedsSheppStateSpace(radius)
    begin, end = space.allocState(), space.allocState()
    for target, pose in ((begin, start), (end, goal)):
        target.setX(float(pose[0]))
        target.setY(float(pose[1]))
        target.setYaw(float(pose[2]))
    length = space.distance(begin, end)  # m: OMPL scales the unit-radius length by radius
    return space, begin, end, max(int(math.ceil(length / spacing)), 1)


def reeds_shepp_pose_count(start: FloatArray, goal: FloatArray, radius: float,
                           spacing: float = SPACING) -> int:
    """How many poses :func:`reeds_shepp_leg` gives, without sampling them.

    Sampling pose by pose took a third of a tight plan's time, mostly on legs no shorter
    than the best found.
    """
    return _reeds_shepp(start, goal, radius, spacing)[3] + 1


def reeds_shepp_leg(start: FloatArray, goal: FloatArray, radius: float,
                    spacing: float = SPACING, stride: int = 1) -> FloatArray:
    """OMPL's shortest Reeds–Shepp path from ``start`` to ``goal`` (rear axle [x, y, yaw]).

    Rear-axle poses every ``spacing`` m (about), ``start`` and ``goal`` included; with
    ``stride`` only every stride-th of them (exactly ``poses[::stride]``, for a first
    collision check: sampling pose by pose in Python was a third of a tight plan's time).
    """
    space, begin, end, count = _reeds_shepp(start, goal, radius, spacing)
    state = space.allocState()
    steps = range(0, count + 1, stride)
    poses = np.empty((len(steps), 3))
    for index, k in enumerate(steps):
        space.interpolate(begin, end, k / count, state)
        poses[index] = state.getX(), state.getY(), state.getYaw()
    return poses


def drive_curves(curves: FloatArray, geometry: VehicleGeometry, start: FloatArray
                 ) -> tuple[FloatArray, FloatArray]:
    """(antenna, rear axle) poses (K, 3) of the vehicle driving ``curves``' moves.

    From ``start`` (rear axle), its steering ramped as :func:`manoeuvre_poses` ramps it.
    """
    moves = curve_moves(curves, geometry.wheelbase)
    antenna = manoeuvre_poses(moves, geometry, heading=float(start[2]), spacing=SPACING)
    antenna[:, :2] += start[:2]  # the moves begin with the rear axle at the origin
    rear_x, rear_y = geometry.rear_axle(antenna[:, 0], antenna[:, 1], antenna[:, 2])
    return antenna, np.column_stack((rear_x, rear_y, antenna[:, 2]))


def curve_moves(poses: FloatArray, wheelbase: float) -> list[Move]:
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


def travel_directions(poses: FloatArray) -> FloatArray:
    """(K - 1,) +1 where a step of the poses ``(K, 3)`` moves along the heading, -1 against it."""
    return step_facing(np.diff(poses[:, :2], axis=0), poses[:-1, 2])


@dataclass(frozen=True)
class ParkingPlan:
    """A planned manoeuvre into the gap."""

    scene: ParkingScene
    rear_axle: FloatArray  # (K, 3) rear-axle poses, vehicle heading
    antenna: FloatArray  # (K, 3) antenna poses, vehicle heading: the path to send
    waypoint: FloatArray  # (3,) the cusp before the reverse leg
    radius: float  # m, rear-axle turning radius of the curves
    waypoints_tried: int
    # (3,) where the reverse leg ends: the goal, or the start of the shuffle in the gap
    entry: FloatArray
    shuffles: int  # moves in the gap after the reverse leg (0: the leg parks the car)


def arc_poses(pose: FloatArray, direction: int, curvature: float, distances: FloatArray
              ) -> FloatArray:
    """Rear-axle poses (M, 3) ``distances`` (M,) m along an arc from ``pose`` [x, y, yaw].

    ``direction`` +1 forward, -1 reverse; ``curvature`` (1/m) is the steering's
    (tan(alpha) / L: positive steers left), so in reverse a left steer turns the heading right.
    """
    x, y, yaw = (float(value) for value in pose)
    travel = direction * np.asarray(distances, dtype=float)
    heading = yaw + curvature * travel
    if abs(curvature) < 1e-12:
        return np.column_stack((x + travel * math.cos(yaw), y + travel * math.sin(yaw),
                                heading))
    radius = 1.0 / curvature
    return np.column_stack((x + radius * (np.sin(heading) - math.sin(yaw)),
                            y - radius * (np.cos(heading) - math.cos(yaw)), heading))


def inflated_footprint(footprint: FloatArray, margin: float) -> FloatArray:
    """The footprint (P, 2) grown by ``margin`` (m) on every side (its box if not convex)."""
    planes = half_planes(footprint)
    if planes is None:
        (x0, y0), (x1, y1) = footprint.min(axis=0) - margin, footprint.max(axis=0) + margin
        return np.array([[x1, y1], [x0, y1], [x0, y0], [x1, y0]])
    normals, offsets = planes
    offsets = offsets + margin
    # Vertex i is where edge i - 1's line meets edge i's, both moved out.
    before, before_offsets = np.roll(normals, 1, axis=0), np.roll(offsets, 1)
    corners = np.empty_like(footprint)
    for index in range(len(footprint)):
        matrix = np.vstack((before[index], normals[index]))
        corners[index] = np.linalg.solve(matrix, [before_offsets[index], offsets[index]])
    return corners


@dataclass(frozen=True)
class ShuffleMove:
    """One move out of the gap: rear-axle poses (M, 3) up to where the body would touch."""

    poses: FloatArray  # (M, 3) from the move's start to its last clear pose
    stop: int  # index of the pose a stop margin before that: where it stops at a cusp


def shuffle_out(scene: ParkingScene, costmap: Costmap, footprint: FloatArray,
                curvature: float, stop_margin: float) -> list[ShuffleMove]:
    """The moves out of the gap from the parked pose, as a driver leaves it.

    Planned backwards, as unparking is: straight back toward the car behind, then forward
    steered out (left, at ``curvature`` 1/m) and back steered in (right), each as far as the
    body, grown by GAP_CLEARANCE, stays clear of the cars and the curb, and stopped
    ``stop_margin`` (m) before that where the next move begins (a cusp); every move turns
    the nose further out. The list stops at MAX_SHUFFLES moves, before a move shorter than
    MIN_SHUFFLE_M, or after one that nothing stops within a car length (it has left the
    gap). Driven in reverse order and direction, they are the shuffle that ends a tight
    parking (:func:`shuffle_in`).
    """
    grown = inflated_footprint(footprint, GAP_CLEARANCE)
    distances = np.arange(SHUFFLE_STEP, scene.car_length + 1e-9, SHUFFLE_STEP)
    margin = int(round(stop_margin / SHUFFLE_STEP))
    pose, moves = np.asarray(scene.goal, dtype=float), []
    for number in range(MAX_SHUFFLES):
        direction = -1 if number % 2 == 0 else 1
        steer = 0.0 if number == 0 else curvature * direction  # out forward, in reverse
        poses = np.vstack((pose[None], arc_poses(pose, direction, steer, distances)))
        hits = np.flatnonzero(colliding_poses(costmap, grown, poses))
        clear = int(hits[0]) - 1 if hits.size else len(poses) - 1  # the last clear pose
        stop = clear - margin if hits.size else clear
        if stop * SHUFFLE_STEP < MIN_SHUFFLE_M:
            break
        moves.append(ShuffleMove(poses[:clear + 1], stop))
        if not hits.size:
            break  # nothing stopped it within a car length: it has left the gap
        pose = poses[stop]
    return moves


def shuffle_in(moves: list[ShuffleMove]) -> FloatArray:
    """Rear-axle poses (M, 3) of the shuffle into the gap: ``moves`` out, last first, reversed.

    Each move stops where the next begins; the last, where the reverse leg ends, runs its
    full length when the leg goes on into it (an even count of moves: no cusp there).
    """
    last = len(moves) - 1
    pieces = [move.poses[:(len(move.poses) if number == last and len(moves) % 2 == 0
                           else move.stop + 1)][::-1]
              for number, move in enumerate(moves)][::-1]
    return np.vstack([pieces[0], *(piece[1:] for piece in pieces[1:])])


def plan_parallel_parking(geometry: VehicleGeometry, footprint: FloatArray,
                          steering_limit: float, gap_lengths: float = GAP_LENGTHS,
                          path_values: Mapping[str, Any] | None = None) -> ParkingPlan:
    """Forward along the lane to a waypoint, back into the gap, and shuffle if it is tight.

    The reverse leg ends at the parked pose if any clear manoeuvre does (the fewest cusps),
    else at the pose after one move more of :func:`shuffle_out` (backwards from the parked
    pose), and so on: the first such entry pose with a clear manoeuvre wins, and the car
    ends it with that shuffle, forward and back in the gap, at GAP_TURN_MARGIN of the
    steering limit's curvature. The shuffle's cusps keep the first of SHUFFLE_STOP_MARGINS
    with which any entry pose has a clear manoeuvre. Every manoeuvre is checked as driven:
    clear of the scene, and taken by the controller's path preparation (``path_values``'
    parameters, with allow_reversing; default: the schema's with this geometry and steering
    limit) without a note. ParkingError when none is (a gap too short for the turning radius).
    """
    scene = parking_scene(footprint, gap_lengths)
    costmap = scene_costmap(scene)
    radius = turning_radius(geometry, steering_limit)
    curvature = 1.0 / turning_radius(geometry, steering_limit, GAP_TURN_MARGIN)
    if path_values is None:
        path_values = {"wheelbase": geometry.wheelbase,
                       "gps_offset_forward": geometry.gps_offset_forward,
                       "gps_offset_left": geometry.gps_offset_left,
                       "steering_limit": steering_limit}
    path_values = resolve({**path_values, "allow_reversing": True})
    found, tried = reverse_into(scene, costmap, footprint, geometry, radius, scene.goal[None],
                                path_values)
    if found is not None:
        waypoint, (antenna, rear_axle) = found
        return ParkingPlan(scene, rear_axle, antenna, waypoint, radius, tried,
                           scene.goal.copy(), 0)
    most = 0
    for stop_margin in SHUFFLE_STOP_MARGINS:
        moves = shuffle_out(scene, costmap, footprint, curvature, stop_margin)
        most = max(most, len(moves))
        for count in range(1, len(moves) + 1):
            tail = shuffle_in(moves[:count])
            found, attempts = reverse_into(scene, costmap, footprint, geometry, radius, tail,
                                           path_values)
            tried += attempts
            if found is not None:
                waypoint, (antenna, rear_axle) = found
                return ParkingPlan(scene, rear_axle, antenna, waypoint, radius, tried,
                                   tail[0].copy(), count)
    raise ParkingError(
        f"no collision-free parallel parking into a {scene.gap_length:.2f} m gap "
        f"({gap_lengths:g} car lengths of {scene.car_length:.2f} m) at a {radius:.2f} m "
        f"turning radius, with up to {most} moves in the gap: tried {tried} waypoints")


def clear_poses(costmap: Costmap, footprint: FloatArray, poses: FloatArray) -> bool:
    """Whether the footprint at every rear-axle pose (K, 3) is clear of the costmap.

    Every COARSE_STRIDE-th pose first: most legs tried collide, and that finds it for a
    fraction of the cost.
    """
    return not (colliding_poses(costmap, footprint, poses[::COARSE_STRIDE]).any()
                or colliding_poses(costmap, footprint, poses).any())


def accepted(antenna: FloatArray, values: Mapping[str, Any]) -> bool:
    """Whether the controller takes the antenna poses (K, 3) as they are (resolved ``values``).

    Its path preparation notes every change it makes to a path (a too-tight turn followed
    by a drivable curve, or stopped before) after the line that counts the segments; a
    planned path needs none, so one note more refuses it.
    """
    try:
        reference = path_reference(antenna, None, values)
    except PathError:
        return False
    return len(reference.notes) == 1


def reverse_into(scene: ParkingScene, costmap: Costmap, footprint: FloatArray,
                 geometry: VehicleGeometry, radius: float, tail: FloatArray,
                 path_values: Mapping[str, Any]
                 ) -> tuple[tuple[FloatArray, tuple[FloatArray, FloatArray]] | None, int]:
    """(waypoint, driven (antenna, rear axle)) of the best manoeuvre ending with ``tail``.

    ``tail`` (M, 3): rear-axle poses from the reverse leg's end to the parked pose (the
    shuffle; one pose, the goal, for none), whose driven poses (as many, about) keep
    GAP_CLEARANCE as its own do: the ramp where the reverse leg runs on into it moves them.
    The waypoints tried: headings WAYPOINT_YAWS
    (straight first, then angled toward the curb as a driver noses in), from the lane's
    middle toward the parked cars, along the lane from two car lengths before the gap's
    end to two past it. The first heading with any clear manoeuvre wins; among its
    waypoints the fewest cusps, then the shortest reverse leg, that the controller takes
    (:func:`accepted` with ``path_values``). Also the waypoints tried.
    """
    lane_y = float(scene.start[1])
    lowest = CURB_CLEARANCE + scene.car_width + 0.3  # m: a waypoint beside the parked cars
    tried = 0
    best: tuple[tuple[int, int], FloatArray, tuple[FloatArray, FloatArray]] | None = None
    end = scene.gap_length
    entry = tail[0]
    grown = inflated_footprint(footprint, DRIVEN_GAP_CLEARANCE)
    xs = np.arange(end - 2.0 * scene.car_length, end + 2.0 * scene.car_length, WAYPOINT_STEP)
    ys = np.arange(lane_y, lowest - 1e-9, -WAYPOINT_STEP)
    for yaw in WAYPOINT_YAWS:
        grid = np.array([[x, y, yaw] for y in ys for x in xs]).reshape(-1, 3)
        # The waypoints' own collisions in one call (one each was a tenth of a plan's time).
        for waypoint in grid[~colliding_poses(costmap, footprint, grid)]:
            y = float(waypoint[1])
            tried += 1
            if (best is not None and best[0][0] == 1 and reeds_shepp_pose_count(
                    waypoint, entry, radius) >= best[0][1]):
                continue  # one direction, as the best, and no shorter: cannot win
            # Most legs collide: found on clear_poses' own first poses, sampled alone.
            if colliding_poses(costmap, footprint, reeds_shepp_leg(
                    waypoint, entry, radius, stride=COARSE_STRIDE)).any():
                continue
            backward = reeds_shepp_leg(waypoint, entry, radius)
            directions = travel_directions(backward)
            cusps = 1 + int(np.count_nonzero(np.diff(directions)))
            if directions[0] > 0 or cusps > MAX_CUSPS or (
                    best is not None and (cusps, len(backward)) >= best[0]):
                continue
            if colliding_poses(costmap, footprint, backward).any():
                continue  # its every COARSE_STRIDE-th pose was clear above: the rest here
            # Along the lane at the waypoint's offset from the curb, up to it.
            start = np.array([scene.start[0], y, 0.0])
            forward = reeds_shepp_leg(start, waypoint, radius)
            if np.any(travel_directions(forward) < 0) or not clear_poses(
                    costmap, footprint, forward):
                continue
            driven = drive_curves(np.vstack((forward, backward[1:], tail[1:])),
                                  geometry, start)
            if not clear_poses(costmap, footprint, driven[1]) or (
                    len(tail) > 1 and not clear_poses(costmap, grown,
                                                      driven[1][-len(tail):])):
                continue  # the curves are clear, the car driving them is not
            if not accepted(driven[0], path_values):
                continue  # the controller would bend or stop it (a turn it cannot make)
            best = ((cusps, len(backward)), waypoint.copy(), driven)
        if best is not None:
            break
    return (None if best is None else (best[1], best[2])), tried


def parking_poses(values: Mapping[str, Any], gap_lengths: float = GAP_LENGTHS
                  ) -> FloatArray:
    """Antenna poses (K, 3) of the parallel parking of ``values``' car (resolved values).

    Into a gap ``gap_lengths`` car lengths long.

    Raises:
        ParkingError: no clear manoeuvre for this car (a PathError, as a refused path).
    """
    plan = plan_parallel_parking(VehicleGeometry.from_parameters(values),
                                 footprint_polygon(values), float(values["steering_limit"]),
                                 gap_lengths, values)
    return plan.antenna
