# SPDX-License-Identifier: Apache-2.0
"""Paths as Nav2's planners publish them, in all four directions, through the control loop.

- NavFn (Nav2's default) and Theta*: poses on a costmap grid, every orientation the identity
  but the last (the goal's): "no orientation", so the geometry says which way the path goes.
  Before, a path heading more than 90 degrees from +x was refused as "path starts by
  reversing: the robot drives forward only" while the same path with true yaws drove.
- Smac Hybrid-A* and State Lattice: each pose has the vehicle's heading, the poses of a
  reverse segment facing against the travel: the path ends at the cusp, and one that starts
  by reversing is refused.
- Regulated-Pure-Pursuit-style hand paths: waypoints with their segments' headings.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.model import rk4_step, wrap_angle
from mpc_tracker.control.reference import PathError, path_reference
from mpc_tracker.control.vehicle_frame import antenna_twist
from mpc_tracker.params import resolve

DIRECTIONS = {"east": 0.0, "north": 0.5 * math.pi, "west": math.pi, "south": -0.5 * math.pi}
GRID = 0.05  # m: a costmap's resolution
START = np.array([3.0, -2.0])


def rotated(local: np.ndarray, heading: float) -> np.ndarray:
    """Points ``(K, 2)`` given along +x turned to ``heading`` about START."""
    c, s = math.cos(heading), math.sin(heading)
    return START + local @ np.array([[c, s], [-s, c]])


def gentle_curve(length: float = 25.0) -> np.ndarray:
    """NavFn's path along +x: its gradient descent's points, about a cell apart (to 1 mm).

    Straight, then a 1.5 m sideways shift over 10 m.
    """
    x = np.arange(0.0, length + 1e-9, GRID)
    y = np.where(x < 10.0, 0.0, 1.5 * np.sin(0.5 * np.pi * np.clip((x - 10.0) / 10.0, 0, 1)) ** 2)
    return np.column_stack([x, y])


def theta_star_line() -> np.ndarray:
    """Theta*'s path along +x in open space: one any-angle line between two cell centres,
    a point every cell."""
    end = np.array([25.0, 1.5])
    return np.outer(np.linspace(0.0, 1.0, int(np.hypot(*end) / GRID) + 1), end)


PLANNER_LINES = {"navfn": gentle_curve, "theta_star": theta_star_line}


def grid_planner_path(heading: float, goal_yaw: float, planner: str = "navfn") -> np.ndarray:
    """NavFn/Theta*: identity orientation (yaw 0) on every pose but the goal's."""
    xy = np.round(rotated(PLANNER_LINES[planner](), heading), 3)
    yaw = np.zeros(len(xy))
    yaw[-1] = goal_yaw
    return np.column_stack([xy, yaw])


def true_headings(xy: np.ndarray, reverse: np.ndarray | None = None) -> np.ndarray:
    """Each pose facing its travel direction; where ``reverse``, facing against it."""
    step = np.diff(xy, axis=0)
    travel = np.arctan2(step[:, 1], step[:, 0])
    travel = np.append(travel, travel[-1])
    if reverse is not None:
        travel = np.where(reverse, travel + math.pi, travel)
    return np.column_stack([xy, wrap_angle(travel)])


def smac_path(heading: float, starts_reversing: bool = False) -> tuple[np.ndarray, float]:
    """Smac Hybrid-A*/State Lattice: forward 10 m, then backing 6 m into a lane 0.6 m over.

    Returns the poses and the forward length before the cusp. ``starts_reversing``: the car
    first backs 4 m into the next lane, then drives forward.
    """
    def shift(u: np.ndarray, length: float) -> np.ndarray:
        return 0.6 * np.sin(0.5 * np.pi * u / length) ** 2

    if starts_reversing:
        u = np.arange(0.0, 4.0 + 1e-9, 0.25)
        back = np.column_stack([-u, shift(u, 4.0)])
        ahead = np.column_stack([np.arange(-3.75, 10.0 + 1e-9, 0.25), np.full(56, 0.6)])
        local = np.vstack([back, ahead])
        reverse = np.arange(len(local)) < len(back) - 1
        return true_headings(rotated(local, heading), reverse), math.nan
    ahead = np.column_stack([np.arange(0.0, 10.0 + 1e-9, 0.25), np.zeros(41)])
    u = np.arange(0.25, 6.0 + 1e-9, 0.25)
    back = np.column_stack([10.0 - u, shift(u, 6.0)])
    local = np.vstack([ahead, back])
    reverse = np.arange(len(local)) >= len(ahead) - 1
    return true_headings(rotated(local, heading), reverse), 10.0


def hand_path(heading: float) -> np.ndarray:
    """What one writes for Regulated Pure Pursuit by hand: an L, 12 m then a 90° left turn
    of radius 6 m and 8 m on, a pose every 0.5 m facing its segment."""
    straight = np.column_stack([np.arange(0.0, 12.0, 0.5), np.zeros(24)])
    angle = np.linspace(0.0, 0.5 * np.pi, 20)
    turn = np.column_stack([12.0 + 6.0 * np.sin(angle), 6.0 - 6.0 * np.cos(angle)])
    after = np.column_stack([np.full(16, 18.0), np.arange(6.5, 14.0 + 1e-9, 0.5)])
    return true_headings(rotated(np.vstack([straight, turn, after]), heading))


def drive(poses: np.ndarray, heading: float, seconds: float) -> tuple[np.ndarray, float]:
    """A car at the path's start facing ``heading`` driven by the control loop.

    Returns the states ``(n, 3)`` and the largest distance from the path's polyline (m).
    """
    loop = ControlLoop(resolve({"path_speed": 1.5}))
    outcome = loop.receive_path(poses, None, "map")
    assert outcome.accepted, outcome.message
    geometry = loop.settings.geometry
    state = np.array([*poses[0, :2], heading])
    command, states = np.zeros(2), []
    for k in range(int(seconds / 0.1)):
        time = 0.1 * k
        fix = Fix(int(round(time * 1e9)), "map", "gps_link", state.copy(),
                  antenna_twist(command, geometry))
        decision = loop.receive_odometry(fix, time)
        assert decision.step is not None, decision.message
        command = decision.command
        state = rk4_step(state, command, geometry, 0.1)
        states.append(state)
    states = np.array(states)
    return states, float(max(_polyline_distance(poses[:, :2], p) for p in states[:, :2]))


def _polyline_distance(xy: np.ndarray, point: np.ndarray) -> float:
    start, step = xy[:-1], np.diff(xy, axis=0)
    t = np.clip(np.einsum("ij,ij->i", point - start, step)
                / np.maximum(np.einsum("ij,ij->i", step, step), 1e-12), 0.0, 1.0)
    return float(np.min(np.hypot(*(start + t[:, None] * step - point).T)))


@pytest.mark.parametrize("direction", DIRECTIONS)
@pytest.mark.parametrize("goal_turn", [0.0, 0.5 * math.pi, math.pi])
@pytest.mark.parametrize("planner", PLANNER_LINES)
def test_grid_planner_paths_drive_in_every_direction_whatever_the_goal_orientation(
        planner, direction, goal_turn):
    heading = DIRECTIONS[direction]
    poses = grid_planner_path(heading, wrap_angle(heading + goal_turn), planner)
    reference = path_reference(poses, None, resolve())
    assert reference.cusp is None and reference.end_warning == ""
    assert reference.path.length == pytest.approx(25.0, abs=0.6)
    # The reference heads where the path goes, not where the identity quaternions point.
    start = reference.states_along(np.array([1.0]))[0]
    ahead = poses[np.searchsorted(np.hypot(*(poses[:, :2] - poses[0, :2]).T), 2.0), :2]
    assert abs(wrap_angle(start[2] - math.atan2(*(ahead - poses[0, :2])[::-1]))) < 0.02
    states, off_path = drive(poses, heading, 10.0)
    assert np.hypot(*(states[-1, :2] - poses[0, :2])) > 8.0  # it drove
    assert off_path < 0.15


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_navfn_paths_with_every_orientation_identity_drive(direction):
    poses = grid_planner_path(DIRECTIONS[direction], goal_yaw=0.0)  # goal facing +x too
    assert np.all(poses[:, 2] == 0.0)
    reference = path_reference(poses, None, resolve())
    assert reference.cusp is None
    assert reference.path.length == pytest.approx(25.0, abs=0.5)


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_the_same_path_with_true_yaws_drives_as_the_identity_one(direction):
    heading = DIRECTIONS[direction]
    identity = grid_planner_path(heading, goal_yaw=wrap_angle(heading + 1.0))
    true = true_headings(identity[:, :2])
    a, b = path_reference(identity, None, resolve()), path_reference(true, None, resolve())
    assert a.cusp is None and b.cusp is None
    s = np.linspace(0.0, a.path.length, 200)
    np.testing.assert_allclose(a.states_along(s), b.states_along(s), atol=1e-9)


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_smac_paths_end_at_their_reverse_segment_in_every_direction(direction):
    heading = DIRECTIONS[direction]
    poses, forward = smac_path(heading)
    reference = path_reference(poses, None, resolve())
    assert reference.path.length == pytest.approx(forward, abs=0.05)
    assert reference.cusp == pytest.approx(tuple(rotated(np.array([[10.0, 0.0]]), heading)[0]),
                                           abs=1e-9)
    assert "reversing" in reference.end_warning
    start = reference.states_along(np.array([1.0]))[0]
    assert abs(wrap_angle(start[2] - heading)) < 0.05


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_smac_paths_that_start_by_reversing_are_refused_in_every_direction(direction):
    poses, _ = smac_path(DIRECTIONS[direction], starts_reversing=True)
    with pytest.raises(PathError, match="path starts by reversing"):
        path_reference(poses, None, resolve())


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_hand_written_paths_drive_in_every_direction(direction):
    heading = DIRECTIONS[direction]
    poses = hand_path(heading)
    reference = path_reference(poses, None, resolve())
    assert reference.cusp is None and reference.end_warning == ""
    states, off_path = drive(poses, heading, 12.0)
    assert np.hypot(*(states[-1, :2] - poses[0, :2])) > 10.0
    assert off_path < 0.3


def test_a_navfn_path_message_heading_west_is_read_without_orientations():
    nav_msgs = pytest.importorskip("nav_msgs.msg")
    from geometry_msgs.msg import PoseStamped

    from mpc_tracker.messages import path_arrays

    message = nav_msgs.Path()
    for x, y, _ in grid_planner_path(math.pi, goal_yaw=0.3):
        entry = PoseStamped()  # orientation left at identity, as NavFn leaves it
        entry.pose.position.x, entry.pose.position.y = float(x), float(y)
        message.poses.append(entry)
    last = message.poses[-1].pose.orientation
    last.z, last.w = math.sin(0.15), math.cos(0.15)  # the goal's orientation
    poses, stamps = path_arrays(message)
    assert stamps is None and np.all(poses[:-1, 2] == 0.0)
    reference = path_reference(poses, None, resolve())
    assert reference.cusp is None and reference.path.length == pytest.approx(25.0, abs=0.6)
