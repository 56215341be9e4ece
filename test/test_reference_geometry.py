# SPDX-License-Identifier: Apache-2.0
"""Path geometry, speed profiles and the state estimator behind the path references."""

import math

import numpy as np
import pytest

from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.path_geometry import build_geometry, heading_along
from mpc_tracker.control.reference import path_reference
from mpc_tracker.control.speed_profile import speed_profile
from mpc_tracker.params import resolve


def circle_points(angles, radius=10.0):
    return np.column_stack((radius * np.cos(angles), radius * np.sin(angles)))


def test_resampling_is_uniform_in_arc_length_whatever_the_waypoint_spacing():
    rng = np.random.default_rng(4)
    angles = np.sort(rng.uniform(0.0, 1.5 * np.pi, 60))  # gaps from centimetres to metres
    angles = np.concatenate(([0.0], angles, [1.5 * np.pi]))
    geometry = build_geometry(circle_points(angles), resolution=0.1)
    assert np.allclose(np.diff(geometry.s), geometry.s[1], rtol=1e-9)
    assert geometry.length == pytest.approx(15.0 * np.pi, rel=2e-3)
    inner = slice(20, -20)
    assert np.abs(geometry.curvature[inner] - 0.1).max() < 0.01


def test_duplicate_waypoints_change_nothing():
    angles = np.linspace(0.0, np.pi, 40)
    points = circle_points(angles)
    doubled = np.repeat(points, 3, axis=0)
    a, b = build_geometry(points), build_geometry(doubled)
    assert np.allclose(a.xy, b.xy) and np.allclose(a.curvature, b.curvature)


def test_smoothing_makes_the_curvature_of_noisy_waypoints_usable():
    rng = np.random.default_rng(1)
    angles = np.linspace(0.0, 2 * np.pi, 126)[:-1]  # 0.5 m apart
    noisy = circle_points(angles) + rng.normal(0.0, 0.02, (125, 2))
    raw = build_geometry(noisy, resolution=0.1)
    smoothed = build_geometry(noisy, resolution=0.1, smoothing=1.5)
    assert raw.closed and smoothed.closed
    raw_spread = np.std(raw.curvature - 0.1)
    smooth_spread = np.std(smoothed.curvature - 0.1)
    assert smooth_spread < 0.02 < raw_spread
    assert smooth_spread < raw_spread / 4
    # Local quadratic smoothing does not shrink the circle (a moving average would).
    assert np.mean(np.hypot(*smoothed.xy.T)) == pytest.approx(10.0, abs=0.005)


def test_clean_waypoints_are_not_moved_by_smoothing():
    points = circle_points(np.linspace(0.0, np.pi, 300))
    geometry = build_geometry(points, smoothing=1.0)
    assert np.abs(np.hypot(*geometry.xy.T) - 10.0).max() < 1e-3


def test_heading_ode_relaxes_onto_the_path_heading_after_a_curvature_change():
    """Line then arc: the heading lags the tangent like a trailer, by asin(a kappa) at last."""
    line = np.column_stack((np.linspace(-20.0, 0.0, 201), np.zeros(201)))
    arc = circle_points(np.linspace(-np.pi / 2, 0.5 * np.pi, 600))[1:] + (0.0, 10.0)
    geometry = build_geometry(np.vstack((line, arc)), resolution=0.05)
    heading = heading_along(geometry, VehicleGeometry(2.5, 1.25, 0.0))
    beta = geometry.tangent - heading.heading
    on_line = geometry.s < 15.0
    assert np.abs(beta[on_line]).max() < 1e-3
    deep_in_arc = geometry.s > 20.0 + 15.0
    assert np.allclose(beta[deep_in_arc], math.asin(0.125), atol=2e-3)
    # The antenna reaches the arc before the heading has turned: no instant jump.
    assert np.abs(np.diff(beta)).max() < 0.01


def test_negative_offsets_integrate_backwards_and_stay_bounded():
    geometry = build_geometry(circle_points(np.linspace(0.0, np.pi, 400)), resolution=0.1)
    heading = heading_along(geometry, VehicleGeometry(2.5, -1.0, 0.3))
    beta = geometry.tangent - heading.heading
    assert np.allclose(beta, math.asin(-0.1), atol=1e-4)
    assert np.all(heading.speed_ratio > 0.9)


def test_speed_profile_respects_lateral_acceleration_and_ends_at_rest():
    values = resolve({"path_speed": 5.0, "speed_limit": 6.0, "lateral_acceleration_limit": 1.0})
    x = np.linspace(0.0, 40.0, 81)
    straight_then_arc = np.vstack((np.column_stack((x - 40.0, np.zeros_like(x))),
                                   circle_points(np.linspace(-np.pi / 2, 0.0, 100))[1:]
                                   + (0.0, 10.0)))
    poses = np.column_stack((straight_then_arc, np.full(len(straight_then_arc), np.nan)))
    reference = path_reference(poses, None, values)
    speed, s = reference.speed, reference.path.s
    in_arc = (s > 45.0) & (s < s[-1] - 12.0)
    assert np.allclose(speed[in_arc], math.sqrt(1.0 * 10.0), rtol=2e-3)
    assert speed[-1] == 0.0
    # Deceleration never exceeds the limit: w^2 falls by at most 2 d ds.
    assert np.all(np.diff(speed**2) >= -2.0 * 1.0 * np.diff(s) - 1e-9)
    assert speed.max() == pytest.approx(5.0)


def test_closed_profiles_are_periodic():
    s = np.linspace(0.0, 100.0, 1001)
    caps = np.where((s > 40.0) & (s < 50.0), 1.0, np.inf)
    speed = speed_profile(s, 4.0, caps, 1.0, 1.0, closed=True)
    assert speed[0] == speed[-1] and speed.min() == pytest.approx(1.0)
    assert np.all(np.abs(np.diff(speed**2)) <= 2.0 * np.diff(s) + 1e-9)


def test_state_estimator_averages_gps_noise_without_lag():
    geometry = VehicleGeometry()
    estimator = StateEstimator(geometry, 0.1, filter_time=0.3)
    rng = np.random.default_rng(0)
    command = np.array([2.0, 0.1])
    estimator.reset(command)
    from mpc_tracker.control.model import constant_input_trajectory

    times = np.arange(0.0, 20.0, 0.1)
    truth = constant_input_trajectory(np.zeros(3), command, times, geometry)
    errors = []
    for time, state in zip(times, truth, strict=True):
        measured = state + np.r_[rng.normal(0.0, 0.02, 2), 0.0]
        estimate = estimator.estimate(time, measured)
        estimator.record(time, command)
        errors.append(np.hypot(*(estimate[:2] - state[:2])))
    rms = math.sqrt(np.mean(np.square(errors[20:])))
    assert rms < 0.6 * 0.02 * math.sqrt(2.0)
    # Without noise the estimate is the measurement (the model is exact).
    quiet = StateEstimator(geometry, 0.1, filter_time=0.3)
    quiet.reset(command)
    for time, state in zip(times[:50], truth[:50], strict=True):
        assert np.allclose(quiet.estimate(time, state), state, atol=1e-9)
        quiet.record(time, command)


def test_state_estimator_resets_on_a_jump():
    estimator = StateEstimator(VehicleGeometry(), 0.1, filter_time=1.0)
    estimator.reset(np.zeros(2))
    estimator.estimate(0.0, np.zeros(3))
    jumped = np.array([5.0, 0.0, 0.0])
    assert np.allclose(estimator.estimate(0.1, jumped), jumped)
