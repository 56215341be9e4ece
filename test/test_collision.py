# SPDX-License-Identifier: Apache-2.0
"""Collision checking of the plan (issue 20): the footprint against a costmap, in the core.

A perfect plant (the model itself) at 50 Hz drives a straight path along +x in ``map``; the
costmap is a 40 m x 40 m grid of 0.1 m cells with a square blob of lethal cells. The car's
footprint is the default rectangle: rear-axle centre to front bumper wheelbase + front overhang
(2.5 + 0.9 m), half width 0.9 m.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from bag_helpers import DATA

from mpc_tracker.analysis.evaluation import load_run
from mpc_tracker.analysis.replay_check import replay_check
from mpc_tracker.bag import BagError
from mpc_tracker.control.collision import (
    Costmap,
    colliding_poses,
    footprint_polygon,
    stop_cap,
)
from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.model import rk4_step
from mpc_tracker.control.speed_limit import LowerCap, SpeedCap
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import ParameterError, resolve

STEP = 0.02  # s, the odometry period
EPS = 1e-9
FRONT = 2.5 + 0.9  # m, rear axle to the default footprint's front
COSTMAP = {"use_costmap": True, "costmap_timeout": 0.0}


def grid(blob_x: float, blob_y: float = 0.0, half: float = 0.5, frame_id: str = "map",
         resolution: float = 0.1) -> dict:
    """OccupancyGrid fields: 400 x 400 cells from (-5, -20), lethal within ``half`` of the blob."""
    size, x0, y0 = 400, -5.0, -20.0
    centres = (np.arange(size) + 0.5) * resolution
    x, y = np.meshgrid(x0 + centres, y0 + centres)
    data = np.zeros((size, size), dtype=np.int8)
    data[(np.abs(x - blob_x) <= half) & (np.abs(y - blob_y) <= half)] = 100
    return {"frame_id": frame_id, "resolution": resolution, "width": size, "height": size,
            "origin": (x0, y0, 0.0), "data": data.ravel()}


def blob_start(blob_x: float, half: float = 0.5, resolution: float = 0.1) -> float:
    """x (m) of the blob's near edge: the first lethal cell's near side."""
    centres = -5.0 + (np.arange(400) + 0.5) * resolution
    return float(centres[np.abs(centres - blob_x) <= half].min() - 0.5 * resolution)


def straight(length: float = 200.0) -> np.ndarray:
    x = np.arange(0.0, length + 1e-9, 0.5)
    return np.column_stack([x, np.zeros_like(x), np.full_like(x, math.nan)])


def loop_with(values: dict | None = None, costmap: dict | None = None) -> ControlLoop:
    loop = ControlLoop(resolve({**COSTMAP, **(values or {})}))
    assert loop.receive_path(straight(), None, "map").accepted
    if costmap is not None:
        assert loop.receive_costmap(stamp=0.0, **costmap).accepted
    return loop


def drive(loop: ControlLoop, duration: float, costmaps: dict[float, dict] | None = None,
          start: float = 0.0, state: np.ndarray | None = None, answer=None) -> dict:
    """Run the loop; ``costmaps`` {time: grid fields} arrive (stamped then) before that step.

    ``answer(loop, fix, t)``: the decision (default ``loop.receive_odometry``).
    """
    state = np.zeros(3) if state is None else state.copy()
    command = loop.command.copy()
    pending = sorted((costmaps or {}).items(), key=lambda item: item[0])
    times, speeds, decisions, rears = [], [], [], []
    t = start
    while t < start + duration - EPS:
        while pending and pending[0][0] <= t + EPS:
            when, fields = pending.pop(0)
            assert loop.receive_costmap(stamp=when, **fields).accepted
        twist = antenna_twist(command, loop.settings.geometry)
        fix = Fix(int(round(t * 1e9)), "map", "gps_link", state.copy(), tuple(twist))
        decision = (answer or ControlLoop.receive_odometry)(loop, fix, t)
        command = decision.command
        times.append(t)
        speeds.append(command[0])
        decisions.append(decision)
        rears.append(loop.settings.geometry.rear_axle(*state)[0])
        state = rk4_step(state, command, loop.settings.geometry, STEP)
        t = round(t + STEP, 9)
    rear_x = float(loop.settings.geometry.rear_axle(*state)[0])
    return {"time": np.array(times), "speed": np.array(speeds), "decisions": decisions,
            "front": rear_x + FRONT, "fronts": np.array(rears) + FRONT, "state": state,
            "end": t}


def drive_on(loop: ControlLoop, run: dict, duration: float) -> dict:
    """Go on driving from where ``run`` ended."""
    return drive(loop, duration, start=run["end"], state=run["state"])


def first(run: dict, reason: str):
    return next(d for d in run["decisions"] if d.reason == reason)


# -- the check itself ----------------------------------------------------------------------
def test_the_footprint_covers_cells_it_touches_and_turns_with_the_pose():
    costmap = Costmap.from_grid(**grid(10.0, 0.0, half=0.05), stamp=0.0, threshold=100)
    assert costmap.obstacles.tolist() == [[pytest.approx(9.95), pytest.approx(-0.05)]]
    footprint = footprint_polygon(resolve({}))
    poses = np.array([[10.0 - FRONT - 0.2, 0.0, 0.0],  # front 0.1 m short of the cell
                      [10.0 - FRONT + 0.05, 0.0, 0.0],  # front past it
                      [10.0, 0.0, 0.0],  # the cell under the rear axle
                      [10.0, -2.0, 0.0],  # beside it
                      [10.05, -2.0, math.pi / 2],  # turned left: the car reaches over it
                      [9.91 - FRONT, 0.0, 0.0],  # front 0.01 m into the cell (9.9-10.0 m)
                      [9.87 - FRONT, 0.0, 0.0],  # front 0.08 m from its centre: > half diagonal
                      [9.99 + 0.9, 0.0, 0.0]])  # the back 0.01 m into it
    assert colliding_poses(costmap, footprint, poses).tolist() == [
        False, True, True, False, True, True, False, True]
    bent = np.array([[3.4, 0.9], [-0.9, 0.9], [-0.9, -0.9], [3.4, -0.9], [3.0, 0.0]])
    assert colliding_poses(costmap, bent, poses).tolist() == [  # not convex: the exact test
        False, False, True, False, True, False, False, True]  # a notch in the front misses


@pytest.mark.parametrize("footprint", ["rectangle", "notched"])
def test_no_cell_a_footprint_touches_is_missed_by_shapelys_account(footprint):
    """Random plans, one obstacle cell near each: shapely's distance from the footprint polygon
    to the cell's centre (within half a diagonal: touched) must be a hit, pose by pose.

    The whole-plan box that answers "clear" at once (``plan_box_clear``) and the per-pose
    boxes must never leave out such a cell; a cell shapely finds far from every footprint
    must not stop a convex footprint's pose (the half-planes are exact along the edges).
    """
    from shapely.geometry import Point, Polygon

    rng = np.random.default_rng(7)
    polygon = (footprint_polygon(resolve({})) if footprint == "rectangle" else
               np.array([[3.4, 0.9], [-0.9, 0.9], [-0.9, -0.9], [3.4, -0.9], [3.0, 0.0]]))
    resolution = 0.1
    half_diagonal = resolution * math.sqrt(0.5)
    touched = 0
    for _ in range(400):
        start = rng.uniform(-5.0, 5.0, 2)
        corner = polygon[rng.integers(len(polygon))]
        # Half the plans turn that corner of the last footprint onto an axis, where it meets
        # the edge of a box around the poses; the others head anywhere.
        heading = (rng.uniform(-math.pi, math.pi) if rng.random() < 0.5 else
                   0.5 * math.pi * rng.integers(4) - math.atan2(corner[1], corner[0]))
        headings = np.full(21, heading)
        steps = 0.2 * np.column_stack((np.cos(headings), np.sin(headings)))
        poses = np.column_stack((start + np.cumsum(steps, axis=0), headings))
        x, y, yaw = poses[rng.choice([0, -1]) if rng.random() < 0.6 else rng.integers(21)]
        c, s = math.cos(yaw), math.sin(yaw)
        near = (np.array([x + c * corner[0] - s * corner[1], y + s * corner[0] + c * corner[1]])
                + rng.uniform(-0.12, 0.12, 2) if rng.random() < 0.7
                else np.array([x, y]) + rng.uniform(-5.0, 5.0, 2))
        data = np.zeros((400, 400), dtype=np.int8)
        column, row = (np.floor((near - (-20.0)) / resolution)).astype(int)
        data[row, column] = 100
        costmap = Costmap.from_grid("map", 0.0, resolution, 400, 400, (-20.0, -20.0, 0.0),
                                    data.ravel(), 100)
        cell = Point(*costmap.obstacles[0])
        hits = colliding_poses(costmap, polygon, poses)
        for k, (x, y, yaw) in enumerate(poses):
            c, s = math.cos(yaw), math.sin(yaw)
            placed = Polygon(np.column_stack((x + c * polygon[:, 0] - s * polygon[:, 1],
                                              y + s * polygon[:, 0] + c * polygon[:, 1])))
            distance = placed.distance(cell)
            if distance <= half_diagonal - 1e-9:
                touched += 1
                assert hits[k], (k, distance)
            elif distance > half_diagonal + 1e-9 and footprint == "rectangle":
                # Convex: the half-planes reach past the polygon only at its corners.
                assert not hits[k] or distance <= resolution, (k, distance)
    assert touched > 200  # the cells did land under footprints


@pytest.mark.parametrize("side", [-1.0, 1.0])
def test_a_cell_just_beyond_the_farthest_corner_is_a_hit_on_either_side(side):
    """The front-left corner, the footprint's farthest point from the rear axle, turned to
    point along -x or +x: the cell whose centre is 0.055 m beyond it (within half a diagonal)
    lies just outside a box of the corner's reach, so the plan's box must be wider."""
    footprint = footprint_polygon(resolve({}))
    reach = math.hypot(3.4, 0.9)
    heading = math.atan2(-0.9, 3.4) + (math.pi if side < 0 else 0.0)
    corner_x = -20.0 + 0.1 * (100.05 if side < 0 else 100.95)  # 0.005 m inside cell 100
    data = np.zeros((400, 400), dtype=np.int8)
    data[200, 99 if side < 0 else 101] = 100  # centre 0.055 m beyond the corner along x
    costmap = Costmap.from_grid("map", 0.0, 0.1, 400, 400, (-20.0, -20.0, 0.0), data.ravel(),
                                100)
    pose = np.array([[corner_x - side * reach, 0.05, heading]])
    assert colliding_poses(costmap, footprint, pose).tolist() == [True]
    pose[0, 0] -= side * 0.02  # 0.075 m from the centre: beyond half a diagonal
    assert colliding_poses(costmap, footprint, pose).tolist() == [False]


def test_unknown_and_inscribed_cells_are_free_at_the_default_threshold():
    fields = grid(10.0)
    data = fields["data"].copy()
    data[data == 100] = -1
    assert len(Costmap.from_grid(**{**fields, "data": data}, stamp=0.0, threshold=100)
               .obstacles) == 0
    data[data == -1] = 99
    assert len(Costmap.from_grid(**{**fields, "data": data}, stamp=0.0, threshold=100)
               .obstacles) == 0
    assert len(Costmap.from_grid(**{**fields, "data": data}, stamp=0.0, threshold=99)
               .obstacles) == 100


def test_the_stop_cap_brakes_gently_when_it_can_and_at_the_hard_limit_when_it_must():
    gentle = stop_cap(4.0, 1.0, 2.0, 1.0, 2.0)
    assert gentle.deceleration == 1.0 and gentle.overshoot == 0.0
    assert gentle.cap.at(1.0) == pytest.approx(math.sqrt(8.0))  # above the speed: no jump
    assert gentle.cap.at(1.0 + math.sqrt(8.0)) == 0.0  # stopped: 8 / 2 = 4 m driven at most
    harder = stop_cap(1.5, 0.0, 2.0, 1.0, 2.0)
    assert harder.deceleration == pytest.approx(4.0 / 3.0) and harder.overshoot == 0.0
    late = stop_cap(0.5, 0.0, 2.0, 1.0, 2.0)
    assert late.deceleration == 2.0 and late.overshoot == pytest.approx(0.5)
    assert late.cap.at(0.0) == 2.0 and late.cap.at(0.5) == pytest.approx(1.0)


def test_the_lower_of_two_caps_binds():
    both = LowerCap(SpeedCap(1.5), SpeedCap(0.0, 0.0, 2.0, 1.0))
    assert both.at(0.0) == 1.5 and both.at(1.0) == 1.0
    assert both.bounds(0.0, 3, 1.0, 2.0).tolist() == [1.5, 1.0, 0.0]
    assert LowerCap(SpeedCap(), SpeedCap()).bounds(0.0, 3, 1.0, 2.0) is None


# -- through the control loop ----------------------------------------------------------------
def test_an_obstacle_on_the_path_ahead_stops_the_car_before_it_with_margin():
    loop = loop_with(costmap=grid(20.0))
    run = drive(loop, 20.0)
    edge = blob_start(20.0)
    margin = edge - run["front"]
    assert 0.0 < margin < 1.0, margin  # before it, and not far before it
    assert run["speed"][-50:].max() == 0.0  # standing
    warned = first(run, "collision")
    assert warned.level == "warn" and "obstacle on the plan in 2 s" in warned.message
    values = warned.values
    assert values["collision"] == "blocked"
    assert values["time_to_collision_s"] == pytest.approx(2.0)  # the horizon's end, 20 x 0.1 s
    assert values["overshoot_m"] == 0.0
    rates = np.diff(run["speed"]) / STEP
    assert rates.min() >= -loop.settings.acceleration_limit - 1e-6  # within the physics


def test_the_check_made_after_the_command_drives_exactly_as_the_step_with_it():
    """The node sends step_odometry's command, then check_step (outside the latency)."""
    unchecked = []

    def split(loop, fix, t):
        decision = loop.step_odometry(fix, t)
        unchecked.append(decision)
        return loop.check_step(decision)

    def never_checked(loop, fix, t):  # the next step checks the previous plan first
        return loop.step_odometry(fix, t)

    whole = drive(loop_with(costmap=grid(20.0)), 20.0)
    halves = drive(loop_with(costmap=grid(20.0)), 20.0, answer=split)
    alone = drive(loop_with(costmap=grid(20.0)), 20.0, answer=never_checked)
    assert np.array_equal(whole["speed"], halves["speed"])
    assert np.array_equal(whole["speed"], alone["speed"])
    assert whole["speed"][-50:].max() == 0.0  # it did stop for the blob
    assert [d.reason for d in halves["decisions"]] == [d.reason for d in whole["decisions"]]
    assert "collision" not in unchecked[0].values  # the check came after the command
    assert first(halves, "collision").values["collision"] == "blocked"


def test_an_obstacle_beside_the_path_does_not_slow_the_car():
    beside = drive(loop_with(costmap=grid(20.0, blob_y=1.6)), 14.0)  # 0.5 m from the side
    free_loop = ControlLoop(resolve({}))
    assert free_loop.receive_path(straight(), None, "map").accepted
    free = drive(free_loop, 14.0)
    assert np.array_equal(beside["speed"], free["speed"])
    assert all(d.values["collision"] == "clear" for d in beside["decisions"])
    assert beside["front"] > 25.0  # past the blob


def test_an_obstacle_appearing_late_is_stopped_for_within_the_physics_and_reported():
    # Cruising at 2 m/s from about 3 s; at 10 s the blob appears 1.5 m ahead of the bumper:
    # more than the 1 m the hard limit (2 m/s^2) needs, less than the path deceleration's 2 m.
    cruise = drive(loop_with(costmap=grid(-3.0)), 10.0)  # a blob behind the car: clear
    front_at_10 = cruise["fronts"][-1] + 2.0 * STEP
    loop = loop_with(costmap=grid(-3.0))
    near = front_at_10 + 1.5 + 0.5  # the blob's centre: its edge 1.5 m ahead
    run = drive(loop, 16.0, {10.0: grid(near)})
    warned = first(run, "collision")
    assert warned.level == "warn"
    assert 1.0 < warned.values["braking_mps2"] <= 2.0  # harder than the path's, within limits
    assert warned.values["overshoot_m"] == 0.0
    assert run["front"] < blob_start(near)
    rates = np.diff(run["speed"]) / STEP
    assert rates.min() >= -loop.settings.acceleration_limit - 1e-6


def test_an_obstacle_too_close_to_stop_for_brakes_at_the_limit_and_says_so():
    cruise = drive(loop_with(costmap=grid(-3.0)), 10.0)
    front_at_10 = cruise["fronts"][-1] + 2.0 * STEP
    near = front_at_10 + 0.3 + 0.5  # 0.3 m ahead at 2 m/s: 1 m needed
    run = drive(loop_with(costmap=grid(-3.0)), 13.0, {10.0: grid(near)})
    warned = first(run, "collision")
    assert warned.level == "error" and "cannot stop before it" in warned.message
    assert warned.values["overshoot_m"] > 0.0
    after = run["time"] > 10.05
    rates = np.diff(run["speed"])[after[1:]] / STEP
    assert rates.min() == pytest.approx(-2.0, abs=1e-3)  # the hard limit at once
    assert run["speed"][-1] == 0.0


def test_the_car_drives_on_once_the_obstacle_is_gone():
    run = drive(loop_with(costmap=grid(20.0)), 30.0, {15.0: grid(-3.0)})
    assert run["speed"][(run["time"] > 13.0) & (run["time"] < 15.0)].max() == 0.0
    assert run["speed"][-1] == pytest.approx(2.0)
    assert run["front"] > 25.0


def test_a_goal_blocked_for_collision_timeout_aborts_with_no_valid_control():
    loop = loop_with({"collision_timeout": 3.0}, grid(20.0))
    run = drive(loop, 14.0)
    blocked = first(run, "blocked")
    assert blocked.values["blocked_s"] >= 3.0
    report = loop.goal_report(blocked)
    assert report.outcome == "NO_VALID_CONTROL" and "collision_timeout 3 s" in report.message
    earlier = first(run, "collision")
    assert loop.goal_report(earlier).outcome == ""


def test_no_costmap_or_a_stale_one_is_a_stop():
    loop = loop_with({"costmap_timeout": 0.5})
    run = drive(loop, 0.2)
    assert run["speed"].max() == 0.0
    assert run["decisions"][0].reason == "costmap"
    assert "no costmap" in run["decisions"][0].message
    loop = loop_with({"costmap_timeout": 0.5}, grid(-3.0))  # stamped 0 s
    run = drive(loop, 2.0)
    moving = run["time"] <= 0.5 + EPS
    assert run["speed"][moving][-1] > 0.0
    stale = first(run, "costmap")
    assert stale.level == "warn" and "costmap_timeout 0.5 s" in stale.message
    assert run["speed"][run["time"] > 0.52].max() == 0.0
    assert drive(loop_with({"use_costmap": False}), 1.0)["speed"][-1] > 0.0  # off: no need


@pytest.mark.parametrize("change, words", [
    ({"resolution": math.nan}, "costmap resolution nan m is not a cell size"),
    ({"resolution": 0.0}, "costmap resolution 0 m is not a cell size"),
    ({"width": 0, "data": np.zeros(0, dtype=np.int8)}, "costmap of 0 x 400 cells is empty"),
    ({"data": np.zeros(10, dtype=np.int8)}, "costmap data has 10 values, not width x height"),
])
def test_a_costmap_that_is_none_is_refused_in_one_line_and_the_previous_holds(change, words):
    loop = loop_with(costmap=grid(20.0))
    previous = loop.costmap
    outcome = loop.receive_costmap(stamp=1.0, **{**grid(20.0), **change})
    assert not outcome.accepted and words in outcome.message
    assert "\n" not in outcome.message and "the previous costmap" in outcome.message
    assert loop.costmap is previous
    fresh = loop_with()
    outcome = fresh.receive_costmap(stamp=1.0, **{**grid(20.0), **change})
    assert not outcome.accepted and "no costmap yet" in outcome.message
    assert fresh.costmap is None


ODOM_IN_MAP = (5.0, 2.0, 0.3)  # odom's pose in map (m, m, rad), as map -> odom on /tf


def odom_point(x_map: float, y_map: float) -> tuple[float, float]:
    """The odom coordinates of a point given in map (through ODOM_IN_MAP)."""
    x0, y0, yaw = ODOM_IN_MAP
    dx, dy = x_map - x0, y_map - y0
    return (math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy)


def test_a_costmap_in_another_frame_without_a_transform_is_a_stop_naming_both():
    loop = loop_with()
    assert loop.receive_costmap(stamp=0.0, **grid(20.0, frame_id="odom")).accepted
    decision = drive(loop, 0.1)["decisions"][0]
    assert decision.reason == "costmap_frames" and decision.level == "error"
    assert "costmap frame 'odom' is not the path frame 'map'" in decision.message
    assert "no transform from 'map' to 'odom'" in decision.message
    assert "\n" not in decision.message and decision.command[0] == 0.0


def test_a_costmap_in_odom_is_placed_through_map_to_odom_and_stops_the_car_before_it():
    # Nav2's local costmap lives in odom, the GPS path in map: the blob is drawn in odom
    # coordinates where map (20, 0) lies. Unplaced (read as map) it would be 6 m off the path.
    loop = loop_with({"transform_timeout": 0.0})
    assert loop.receive_transform("map", "odom", *ODOM_IN_MAP, stamp=0.0, static=False) == ""
    x, y = odom_point(20.0, 0.0)
    assert loop.receive_costmap(stamp=0.0, **grid(x, y, frame_id="odom")).accepted
    run = drive(loop, 20.0)
    near_edge = 20.0 - 0.5 * (math.cos(0.3) + math.sin(0.3))  # the turned square's near corner
    margin = near_edge - run["front"]
    assert 0.0 < margin < 1.2, margin
    assert run["speed"][-50:].max() == 0.0
    assert first(run, "collision").values["overshoot_m"] == 0.0
    # The same blob drawn at odom (20, 0): map (24.1, 7.9), far beside the path: no stop.
    beside = loop_with({"transform_timeout": 0.0})
    beside.receive_transform("map", "odom", *ODOM_IN_MAP, stamp=0.0, static=False)
    assert beside.receive_costmap(stamp=0.0, **grid(20.0, frame_id="odom")).accepted
    assert drive(beside, 16.0)["front"] > 25.0


def test_a_stale_transform_is_a_stop_and_a_static_one_never_ages():
    loop = loop_with({"transform_timeout": 0.5})
    loop.receive_transform("map", "odom", *ODOM_IN_MAP, stamp=0.0, static=False)
    behind = grid(*odom_point(-3.0, 0.0), frame_id="odom")  # a blob behind the car
    run = drive(loop, 2.0, {t: behind for t in np.arange(0.0, 2.0, 0.1)})
    assert run["speed"][run["time"] <= 0.5 + EPS][-1] > 0.0
    stale = first(run, "costmap")
    assert "transform map -> odom is 0.52 s old" in stale.message and "transform_timeout 0.5 s" in (
        stale.message)
    assert run["speed"][run["time"] > 0.52].max() == 0.0
    static = loop_with({"transform_timeout": 0.5})
    static.receive_transform("map", "odom", *ODOM_IN_MAP, stamp=0.0, static=True)
    run = drive(static, 2.0, {t: behind for t in np.arange(0.0, 2.0, 0.1)})
    assert all(d.reason != "costmap" for d in run["decisions"])
    assert run["speed"][-1] > 0.0


@pytest.mark.parametrize("frame, age_limit, outcome, words", [
    ("map", 0.5, "CONTROLLER_TIMED_OUT", "costmap is"),  # it stopped coming
    ("odom", 0.0, "TF_ERROR", "no transform from 'map' to 'odom'"),  # no link to the frames
])
def test_a_goal_without_a_usable_costmap_for_collision_timeout_ends(frame, age_limit, outcome,
                                                                     words):
    # A costmap stamped 0 s, then none (or one nothing places under the plan): the robot
    # stops at once; the goal ends once that lasted collision_timeout, as Nav2's
    # controller_server ends one whose costmap timed out, instead of waiting forever.
    loop = loop_with({"costmap_timeout": age_limit, "collision_timeout": 2.0},
                     grid(-3.0, frame_id=frame))
    run = drive(loop, 4.0)
    reasons = [d.reason for d in run["decisions"]]
    first_stop = next(i for i, reason in enumerate(reasons) if reason.startswith("costmap"))
    since, stopped = run["time"][first_stop], run["decisions"][first_stop]
    assert since <= age_limit + 0.02 + EPS and stopped.command[0] == 0.0
    assert loop.goal_report(stopped).outcome == ""  # a stop, not yet the goal's end
    end = next(i for i, reason in enumerate(reasons) if reason in ("costmap_lost", "costmap_tf"))
    ended, lasted = run["decisions"][end], run["time"][end] - since
    assert 2.0 - EPS <= lasted <= 2.0 + STEP + EPS
    report = loop.goal_report(ended)
    assert report.outcome == outcome and words in report.message
    assert "collision_timeout 2 s" in report.message and "\n" not in report.message
    # A fresh costmap in time ends the count: a later loss counts from zero again.
    loop = loop_with({"costmap_timeout": 0.5, "collision_timeout": 2.0}, grid(-3.0))
    run = drive(loop, 4.0, {1.5: grid(-3.0), 3.0: grid(-3.0)})
    assert all(d.reason not in ("costmap_lost", "costmap_tf") for d in run["decisions"])


def test_a_transform_that_is_none_is_refused_and_the_tree_keeps_what_it_had():
    loop = loop_with()
    assert loop.receive_transform("map", "odom", *ODOM_IN_MAP, stamp=1.0, static=False) == ""
    assert "not finite: refused" in loop.receive_transform("map", "odom", math.nan, 0.0, 0.0,
                                                           2.0, False)
    assert "to itself" in loop.receive_transform("odom", "odom", 0.0, 0.0, 0.0, 2.0, False)
    assert "empty frame name" in loop.receive_transform("", "odom", 0.0, 0.0, 0.0, 2.0, False)
    assert loop.frames.lookup("map", "odom").transform.x == 5.0


def blob_update(blob_x: float, value: int = 100, stamp: float = 0.0) -> dict:
    """OccupancyGridUpdate fields: the 12 x 12 cells around (blob_x, 0) of grid(), set to
    ``value`` (its 1 m blob is the 10 x 10 inside), as Nav2 sends a changed window."""
    column = int(round((blob_x - 0.6 + 5.0) / 0.1))
    row = int(round((-0.6 + 20.0) / 0.1))
    inside = np.zeros((12, 12), dtype=np.int8)
    inside[1:11, 1:11] = value
    return {"frame_id": "map", "stamp": stamp, "x": column, "y": row, "width": 12,
            "height": 12, "data": inside.ravel()}


def test_costmap_updates_put_an_obstacle_on_the_plan_and_take_it_away_again():
    # Nav2 sends the whole grid when its window moves and only the changed cells between:
    # the blob arrives as an update of an empty costmap and stops the car as a whole grid
    # with it does; clearing it lets the car drive on; updates keep the costmap fresh.
    held = {"collision_timeout": 100.0}  # blocked from ~8 s to 20 s: not a goal's end here
    whole = drive(loop_with(held, grid(20.0)), 20.0)
    loop = loop_with({**held, "costmap_timeout": 0.5}, grid(-3.0))
    run_parts, state = [], None
    for t in np.arange(0.0, 20.0, 0.2):  # a fresh update every 0.2 s (the blob from the start)
        assert loop.receive_costmap_update(**blob_update(20.0, stamp=t)).accepted
        part = drive(loop, 0.2, start=t, state=state)
        state = part["state"]
        run_parts.append(part)
    speeds = np.concatenate([part["speed"] for part in run_parts])
    assert np.array_equal(speeds, whole["speed"])  # the same stop as with the whole grid
    assert run_parts[-1]["front"] == pytest.approx(whole["front"])
    for t in np.arange(20.0, 28.0, 0.2):  # the blob cleared, by updates as fresh
        assert loop.receive_costmap_update(**blob_update(20.0, value=0, stamp=t)).accepted
        part = drive(loop, 0.2, start=t, state=state)
        state = part["state"]
    assert loop.costmap.obstacles[:, 0].max() < 0.0  # only the blob behind is left
    assert part["front"] > 25.0


@pytest.mark.parametrize("change, words", [
    ({"frame_id": "odom"}, "costmap update in frame 'odom', the costmap's is 'map'"),
    ({"x": 395}, "costmap update of 12 x 12 cells at (395, 194) lies outside the 400 x 400"),
    ({"y": -1}, "lies outside"),
    ({"data": np.zeros(5, dtype=np.int8)}, "costmap update has 5 values, not width x height"),
])
def test_a_costmap_update_that_cannot_be_one_is_refused_and_the_costmap_holds(change, words):
    loop = loop_with(costmap=grid(-3.0))
    previous = loop.costmap
    outcome = loop.receive_costmap_update(**{**blob_update(20.0, stamp=1.0), **change})
    assert not outcome.accepted and words in outcome.message
    assert "the previous costmap (stamped 0.000 s) holds" in outcome.message
    assert "\n" not in outcome.message and loop.costmap is previous
    early = loop_with()
    outcome = early.receive_costmap_update(**blob_update(20.0))
    assert not outcome.accepted and "before any costmap" in outcome.message


@pytest.mark.parametrize("footprint, words", [
    ([1.0, 0.0, 0.0, 1.0], "2 points are no polygon"),
    ([1.0, 0.0, 0.0, 1.0, 0.0], "5 numbers are no list of x, y pairs"),
    ([0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0], "edges 1 and 3 intersect"),  # a bow tie
    ([0.0, 0.0, 1.0, 0.0, 2.0, 0.0], "edges 2 and 3 fold back"),  # a line
    ([0.0, 0.0, 2.0, 0.0, 1.0, 0.0, 0.0, 1.0], "edges 1 and 2 fold back"),
    ([0.0, 0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 1.0], "points 2 and 3 are the same"),
    ([0.0, 0.0, 1.0, 0.0, math.nan, 1.0], "not finite"),
])
def test_a_footprint_that_is_no_polygon_is_refused_when_set(footprint, words):
    with pytest.raises(ParameterError, match="footprint: .*" + words.split(" ")[0]) as error:
        resolve({"footprint": footprint})
    assert words in str(error.value) and "\n" not in str(error.value)


def test_a_footprint_parameter_replaces_the_rectangle():
    values = resolve({"footprint": [4.0, 1.0, -1.0, 1.0, -1.0, -1.0, 4.0, -1.0]})
    assert footprint_polygon(values).tolist() == [[4.0, 1.0], [-1.0, 1.0], [-1.0, -1.0],
                                                  [4.0, -1.0]]
    assert footprint_polygon(resolve({"wheelbase": 3.0, "vehicle_width": 2.0})).tolist() == [
        [3.9, 1.0], [-0.9, 1.0], [-0.9, -1.0], [3.9, -1.0]]


def test_replay_check_refuses_a_run_with_use_costmap_in_one_line():
    run = load_run(DATA / "study3_lockstep" / "bag")
    with pytest.raises(BagError, match="use_costmap") as error:
        replay_check(run, resolve({"use_costmap": True}), 0.0)
    assert "cannot be replay-checked exactly" in str(error.value)
    assert "\n" not in str(error.value)


def test_a_replan_along_the_same_route_keeps_the_stop_and_another_is_checked_afresh():
    loop = loop_with({"collision_timeout": 100.0}, grid(20.0))
    run = drive(loop, 14.0)
    stopped_at = run["front"]
    shifted = straight() + np.array([0.0, 0.05, 0.0])  # Nav2's replan: the route again
    assert loop.receive_path(shifted, None, "map").accepted
    assert loop.blocked is not None
    again = drive_on(loop, run, 6.0)
    assert again["front"] == pytest.approx(stopped_at, abs=0.01)  # no creeping up to it
    assert again["decisions"][-1].values["blocked_s"] > 10.0  # counted from the first block
    x = np.arange(0.0, 200.0, 0.5)
    around = np.column_stack([x, 3.0 / (1.0 + np.exp(-(x - 17.0))), np.full_like(x, math.nan)])
    assert loop.receive_path(around, None, "map").accepted  # a detour 3 m to the left
    assert loop.blocked is None  # released: the new path's plans decide
    detour = drive_on(loop, again, 6.0)
    # Too late to turn away (no reversing): its plans hit the blob too and stop the car
    # again before it, the time blocked counting on from the first block.
    assert loop.blocked is not None
    assert detour["front"] < blob_start(20.0)
    assert detour["speed"][-1] == 0.0
    assert detour["decisions"][-1].values["blocked_s"] > 16.0
