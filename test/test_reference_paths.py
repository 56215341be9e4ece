# SPDX-License-Identifier: Apache-2.0
"""References from paths (nav_msgs/Path poses): bad paths, timed and geometric paths."""

import math

import numpy as np
import pytest

from mpc_tracker.control.model import VehicleGeometry, rk4_step, wrap_angle
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import (
    PathError,
    PathReference,
    TimedPathReference,
    path_reference,
)
from mpc_tracker.control.tracking_step import MpcTracker
from mpc_tracker.params import resolve
from mpc_tracker.sim.simulation import Plant, run_closed_loop

UNKNOWN = math.nan


def circle_poses(radius=10.0, count=629, centre=(0.0, 0.0)):
    angle = np.linspace(0.0, 2.0 * np.pi, count)[:-1]
    return np.stack((centre[0] + radius * np.cos(angle), centre[1] + radius * np.sin(angle),
                     np.full(angle.size, UNKNOWN)), axis=1)


def line_poses(length=20.0, spacing=0.5, yaw=UNKNOWN):
    x = np.arange(0.0, length + 1e-9, spacing)
    return np.stack((x, np.zeros_like(x), np.full_like(x, yaw)), axis=1)


@pytest.mark.parametrize(
    ("poses", "reason"),
    [
        (np.zeros((0, 3)), "path is empty"),
        (np.array([[1.0, 2.0, 0.0]]), "path has 1 pose"),
        (np.tile([3.0, 4.0, UNKNOWN], (5, 1)), "all 5 poses are identical"),
        (np.array([[0.0, 0.0, 0.0], [1.0, math.nan, 0.0], [2.0, 0.0, 0.0]]), "NaN/Inf"),
        (np.array([[0.0, 0.0, 0.0], [1.0, math.inf, 0.0]]), "NaN/Inf"),
        (np.array([[0.0, 0.0, 0.0], [1e8, 0.0, 0.0]]), "not a position in a map frame"),
        (np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1e6, 0.0, 0.0], [2.0, 0.0, 0.0],
                   [3.0, 0.0, 0.0]]), "spike"),
        (np.zeros((3, 4)), "shape"),
    ],
)
def test_bad_paths_raise_a_path_error_with_the_reason(poses, reason):
    with pytest.raises(PathError, match=reason):
        path_reference(poses, None, resolve())


def test_path_error_is_a_value_error():
    assert issubclass(PathError, ValueError)


def test_strictly_increasing_stamps_make_a_timed_reference_anything_else_a_geometric_one():
    poses = line_poses()
    count = len(poses)
    assert isinstance(path_reference(poses, np.arange(count) * 0.5, resolve()),
                      TimedPathReference)
    for stamps in (None, np.zeros(count), np.r_[0.0, np.arange(count - 1)], np.full(count, 3.0)):
        assert isinstance(path_reference(poses, stamps, resolve()), PathReference)


def test_a_path_a_million_metres_away_warns_and_stops_without_raising():
    poses = line_poses()
    poses[:, 0] += 1e6
    reference = path_reference(poses, None, resolve())
    horizon = reference.horizon(0.0, np.array([0.0, 0.0, 0.0]), 20, 0.1)
    assert "from the path" in horizon.warning
    assert np.all(horizon.inputs[:, 0] == 0.0)
    assert horizon.states.shape == (21, 3) and horizon.inputs.shape == (20, 2)


@pytest.mark.parametrize("state", [np.array([0.0, math.nan, 0.0]), np.array([1.0, 2.0])])
def test_a_bad_state_gives_a_warning_not_an_exception(state):
    for stamps in (None, np.arange(41) * 0.5):
        reference = path_reference(line_poses(), stamps, resolve())
        horizon = reference.horizon(0.0, state, 10, 0.1)
        assert "finite" in horizon.warning


def test_robot_beyond_max_path_distance_is_reported():
    reference = path_reference(line_poses(), None, resolve({"max_path_distance": 2.0}))
    near = reference.horizon(0.0, np.array([5.0, 1.9, 0.0]), 10, 0.1)
    assert near.warning == ""
    far = path_reference(line_poses(), None, resolve({"max_path_distance": 2.0}))
    assert "2.10 m from the path" in far.horizon(0.0, np.array([5.0, 2.1, 0.0]), 10, 0.1).warning


def test_reference_inputs_are_consistent_with_the_reference_states():
    """The MPC's residual F(x_r,k, u_r,k) - x_r,k+1 is tiny on a circle with any offsets."""
    for a, b in ((1.25, 0.0), (2.0, 0.5), (-1.0, 0.3), (0.0, 0.4)):
        values = resolve({"gps_offset_forward": a, "gps_offset_left": b, "speed_limit": 3.0})
        geometry = VehicleGeometry(2.5, a, b)
        reference = path_reference(circle_poses(), None, values)
        start = reference.horizon(0.0, np.array([10.0, 0.0, math.pi / 2]), 20, 0.1)
        state = start.states[0]
        # Ramped up to speed by now.
        horizon = reference.horizon(5.0, state, 20, 0.1, start.progress)
        assert horizon.inputs[-1, 0] > 1.5
        predicted = rk4_step(horizon.states[:-1], horizon.inputs, geometry, 0.1)
        residual = predicted - horizon.states[1:]
        residual[:, 2] = wrap_angle(residual[:, 2])
        assert np.abs(residual).max() < 1e-4, (a, b)


@pytest.mark.parametrize(("a", "b"), [(1.25, 0.0), (2.0, 0.5)])
def test_reference_heading_on_a_circle_is_the_steady_state_angle(a, b):
    reference = path_reference(circle_poses(), None, resolve({"gps_offset_forward": a,
                                                              "gps_offset_left": b}))
    beta = reference.path.tangent - reference.heading.heading
    # Antenna circle radius rho: sin(beta) = a / rho (DESIGN section 2).
    assert np.allclose(beta, math.asin(a / 10.0), atol=2e-5)


@pytest.mark.parametrize(("a", "b"), [(1.25, 0.0), (2.0, 0.5)])
def test_circle_of_the_gps_point_is_tracked_with_zero_steady_state_error(a, b):
    values = resolve({"gps_offset_forward": a, "gps_offset_left": b, "path_speed": 2.0,
                      "speed_limit": 3.0})
    reference = path_reference(circle_poses(), None, values)
    settings = MpcSettings.from_parameters(values)
    tracker = MpcTracker(settings, reference)
    start = np.array([10.0, 0.0, reference.heading.heading[0]])
    log = run_closed_loop(tracker, Plant(settings.geometry, start), 50.0)
    progress = np.array([step.reference.progress_m for step in log.steps])
    after_first_lap = progress > reference.path.length
    assert after_first_lap.any()
    errors = reference.cross_track_distance(log.array("states")[:, :2])
    assert errors[after_first_lap].max() < 0.01
    speeds = log.array("commands")[after_first_lap, 0]
    assert np.all(speeds > 1.9)  # it drove the lap at the requested speed, not creeping
    assert all(step.status == "solved" for step in log.steps)


def test_timed_path_reproduces_the_reference_robot_it_was_sampled_from():
    from mpc_tracker.sim.scenarios import STUDY_RUNS

    values = resolve()
    geometry = VehicleGeometry(2.5, 1.25, 0.0)
    robot = STUDY_RUNS["study3"].reference(geometry)
    stamps = np.arange(0.0, 30.0, 0.1)
    poses = robot.state_at(stamps)
    poses[:, 2] = UNKNOWN
    reference = path_reference(poses, stamps, values)
    times = np.linspace(1.0, 28.0, 50)
    expected, got = robot.state_at(times), reference.state_at(times)
    assert np.abs(got[:, :2] - expected[:, :2]).max() < 1e-4
    assert np.abs(wrap_angle(got[:, 2] - expected[:, 2])).max() < 1e-4
    horizon = reference.horizon(10.0, expected[0], 10, 0.1)
    assert np.allclose(horizon.inputs, robot.control, atol=2e-3)


def test_open_path_ends_with_goal_reached_and_a_closed_one_does_not_end():
    values = resolve()
    line = path_reference(line_poses(), None, values)
    assert not line.closed
    assert line.speed[-1] == 0.0
    end = line.horizon(0.0, np.array([19.95, 0.0, 0.0]), 10, 0.1)
    assert end.goal_reached and end.warning == ""
    circle = path_reference(circle_poses(), None, values)
    assert circle.closed and circle.speed.min() > 0.0


def test_a_path_that_needs_reversing_stops_at_the_cusp():
    forward = line_poses(10.0)
    back = line_poses(10.0)[::-1][1:]
    back[:, 1] = 0.5
    back[:, 0] += 0.0
    reference = path_reference(np.vstack((forward, back)), None, resolve())
    assert reference.path.length == pytest.approx(10.0, abs=0.05)
    horizon = reference.horizon(0.0, np.array([9.95, 0.0, 0.0]), 10, 0.1)
    assert "reversing" in horizon.warning and not horizon.goal_reached


def test_pose_yaw_pointing_backwards_marks_a_reverse_segment():
    poses = line_poses(20.0)
    poses[:, 2] = 0.0
    poses[20:, 2] = math.pi  # from x = 10 m the planner wants the robot to back up the line
    reference = path_reference(poses, None, resolve())
    assert reference.path.length == pytest.approx(10.0, abs=0.05)
    assert reference.cusp == (10.0, 0.0)


def test_identity_orientations_on_a_turning_path_are_ignored():
    poses = circle_poses()
    poses[:, 2] = 0.0  # a publisher that left every quaternion at identity
    reference = path_reference(poses, None, resolve())
    assert reference.cusp is None and reference.closed


def _straightforward_states(reference, s):
    """States at arc lengths ``s`` the plain way: Hermite basis per sample, np.interp heading."""
    path, heading = reference.path, reference.heading.heading
    length = path.length
    if path.closed:
        laps = np.floor(s / length)
        local = s - laps * length
    else:
        laps, local = np.zeros_like(s), np.clip(s, 0.0, length)
    index = np.clip(np.searchsorted(path.s, local, side="right") - 1, 0, len(path.s) - 2)
    width = path.s[index + 1] - path.s[index]
    u = np.clip((local - path.s[index]) / width, 0.0, 1.0)[:, None]
    slope = np.column_stack((np.cos(path.tangent), np.sin(path.tangent)))
    w = width[:, None]
    xy = ((2 * u**3 - 3 * u**2 + 1) * path.xy[index] + (u**3 - 2 * u**2 + u) * w * slope[index]
          + (-2 * u**3 + 3 * u**2) * path.xy[index + 1] + (u**3 - u**2) * w * slope[index + 1])
    phi = np.interp(local, path.s, heading) + laps * (heading[-1] - heading[0])
    return np.column_stack((xy, phi))


def _straightforward_inputs(states, step_time, values):
    """Speed and steering of each step, one step at a time with math (see secant_inputs)."""
    a, b, wheelbase = values["gps_offset_forward"], values["gps_offset_left"], values["wheelbase"]
    rear = [(x - a * math.cos(p) + b * math.sin(p), y - a * math.sin(p) - b * math.cos(p))
            for x, y, p in states]
    inputs = []
    for k in range(len(states) - 1):
        turn = states[k + 1, 2] - states[k, 2]
        chord = math.hypot(rear[k + 1][0] - rear[k][0], rear[k + 1][1] - rear[k][1])
        arc = chord * (0.5 * turn / math.sin(0.5 * turn) if abs(turn) > 2e-9 else 1.0)
        speed = min(arc / step_time, values["speed_limit"])
        limit = values["steering_limit"]
        inputs.append((speed, max(-limit, min(limit, math.atan(wheelbase * turn / arc)))))
    return np.array(inputs)


@pytest.mark.parametrize("name", ["circle", "figure_eight", "lane_change"])
def test_path_queries_equal_a_straightforward_computation(name):
    """The per-path tables behind the fast horizon give the plain formulas' numbers."""
    from mpc_tracker.sim.scenarios import track

    values = resolve({})
    poses = track(name).poses
    reference = path_reference(poses, None, values)
    length = reference.path.length
    s = np.concatenate((np.linspace(-2.0, 2.5 * length, 1001), reference.path.s, [length]))
    assert np.abs(reference.states_along(s) - _straightforward_states(reference, s)).max() < 1e-9
    # A horizon from a point near the path, mid-way through a drive.
    state = reference.states_along(np.array([0.3 * length]))[0] + [0.2, -0.1, 0.05]
    start = reference.horizon(0.0, state, 10, 0.1)
    horizon = reference.horizon(30.0, state, 20, 0.1, start.progress)
    assert horizon.states[0, :2] == pytest.approx(state[:2], abs=0.3)
    moving = horizon.inputs[:, 0] * 0.1 > 0.01  # steps of more than 1 cm: well conditioned
    assert moving.all()
    expected = _straightforward_inputs(horizon.states, 0.1, values)
    assert np.abs(horizon.inputs - expected).max() < 1e-9
