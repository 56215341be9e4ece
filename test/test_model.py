# SPDX-License-Identifier: Apache-2.0
"""The vehicle model: kinematics, exact Jacobians, discretisations, the study's matrices."""

import math

import numpy as np
import pytest

from mpc_tracker.control.model import (
    VehicleGeometry,
    constant_input_trajectory,
    dynamics,
    euler_linearization,
    jacobians,
    rk4_linearization,
    rk4_step,
    study_linearization,
    wrap_angle,
)

GEOMETRIES = [VehicleGeometry(2.5, 1.25, 0.0), VehicleGeometry(2.5, 2.0, 0.5),
              VehicleGeometry(4.0, -0.7, -0.3)]


def random_points(count: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    states = np.column_stack((rng.uniform(-100, 100, (count, 2)), rng.uniform(-40, 40, count)))
    inputs = np.column_stack((rng.uniform(0, 5, count), rng.uniform(-0.5, 0.5, count)))
    return states, inputs


def central_difference(function, point: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    columns = []
    for j in range(point.size):
        delta = np.zeros_like(point)
        delta[j] = eps
        columns.append((function(point + delta) - function(point - delta)) / (2 * eps))
    return np.column_stack(columns)


def test_antenna_moves_as_a_point_rigidly_attached_to_a_rear_axle_bicycle():
    geometry = GEOMETRIES[1]
    state = np.array([3.0, -2.0, 0.7])
    speed, steering = 1.5, 0.3
    yaw_rate = speed * math.tan(steering) / geometry.wheelbase
    heading = np.array([math.cos(0.7), math.sin(0.7)])
    normal = np.array([-heading[1], heading[0]])
    a, b = geometry.gps_offset_forward, geometry.gps_offset_left
    expected = (speed - b * yaw_rate) * heading + a * yaw_rate * normal
    derivative = dynamics(state, np.array([speed, steering]), geometry)
    np.testing.assert_allclose(derivative[:2], expected, rtol=1e-12)
    assert derivative[2] == pytest.approx(yaw_rate)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_exact_jacobians_match_finite_differences_at_large_headings(geometry):
    states, inputs = random_points(25)
    jac_state, jac_input = jacobians(states, inputs, geometry)
    for k in range(len(states)):
        fd_state = central_difference(lambda x, k=k: dynamics(x, inputs[k], geometry), states[k])
        fd_input = central_difference(lambda u, k=k: dynamics(states[k], u, geometry), inputs[k])
        np.testing.assert_allclose(jac_state[k], fd_state, atol=1e-6)
        np.testing.assert_allclose(jac_input[k], fd_input, atol=1e-6)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_rk4_step_is_the_textbook_runge_kutta_step_of_the_dynamics(geometry):
    """rk4_step takes a shortcut (complex stage sums); it must equal the four stages."""
    states, inputs = random_points(8, seed=4)
    dt = 0.1
    k1 = dynamics(states, inputs, geometry)
    k2 = dynamics(states + dt / 2 * k1, inputs, geometry)
    k3 = dynamics(states + dt / 2 * k2, inputs, geometry)
    k4 = dynamics(states + dt * k3, inputs, geometry)
    textbook = states + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    np.testing.assert_allclose(rk4_step(states, inputs, geometry, dt), textbook, atol=1e-12)
    # One input for many states, one state for many inputs: the same as one by one.
    together = rk4_step(states, inputs[0], geometry, dt)
    one_by_one = [rk4_step(state, inputs[0], geometry, dt) for state in states]
    np.testing.assert_allclose(together, one_by_one, atol=1e-12)
    _, a_many, b_many = rk4_linearization(states[0], inputs, geometry, dt)
    _, a_one, b_one = rk4_linearization(states[0], inputs[3], geometry, dt)
    np.testing.assert_allclose(a_many[3], a_one, atol=1e-15)
    np.testing.assert_allclose(b_many[3], b_one, atol=1e-15)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_rk4_linearization_is_the_derivative_of_the_rk4_step(geometry):
    states, inputs = random_points(10, seed=2)
    dt = 0.1
    next_states, a_matrix, b_matrix = rk4_linearization(states, inputs, geometry, dt)
    np.testing.assert_allclose(next_states, rk4_step(states, inputs, geometry, dt), atol=1e-12)
    for k in range(len(states)):
        fd_a = central_difference(lambda x, k=k: rk4_step(x, inputs[k], geometry, dt), states[k])
        fd_b = central_difference(lambda u, k=k: rk4_step(states[k], u, geometry, dt), inputs[k])
        np.testing.assert_allclose(a_matrix[k], fd_a, atol=1e-6)
        np.testing.assert_allclose(b_matrix[k], fd_b, atol=1e-6)


def test_euler_linearization_is_identity_plus_dt_times_jacobian():
    states, inputs = random_points(5, seed=3)
    geometry = GEOMETRIES[0]
    next_states, a_matrix, b_matrix = euler_linearization(states, inputs, geometry, 0.05)
    jac_state, jac_input = jacobians(states, inputs, geometry)
    np.testing.assert_allclose(a_matrix, np.eye(3) + 0.05 * jac_state)
    np.testing.assert_allclose(b_matrix, 0.05 * jac_input)
    np.testing.assert_allclose(next_states, states + 0.05 * dynamics(states, inputs, geometry))


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_constant_input_trajectory_is_the_integrated_model(geometry):
    initial = np.array([-1.0, -1.0, 5.0])
    control = np.array([0.5, math.pi / 9])
    state = initial.copy()
    for _ in range(2000):
        state = rk4_step(state, control, geometry, 0.01)
    exact = constant_input_trajectory(initial, control, np.array([20.0]), geometry)[0]
    np.testing.assert_allclose(state, exact, atol=1e-9)


def test_study_matrices_are_its_printed_formulas_with_the_sign_slip():
    state = np.array([0.0, 0.0, 0.3])
    control = np.array([0.5, 0.2])
    dt = 0.1
    a_matrix, b_matrix = study_linearization(state, control, dt)
    v, alpha, x3 = 0.5, 0.2, 0.3
    assert a_matrix[0, 2] == pytest.approx(v * x3 * dt - v / 2 * math.tan(alpha) * dt)
    assert a_matrix[1, 2] == pytest.approx(v * dt - v / 2 * x3 * math.tan(alpha) * dt)
    assert b_matrix[2, 1] == pytest.approx(2 / 5 * v * dt)
    # The exact (1,3) entry has the opposite sign of the study's at this small angle.
    _, exact_a, _ = euler_linearization(state, control, VehicleGeometry(), dt)
    assert exact_a[0, 2] == pytest.approx(
        dt * (-v * math.sin(x3) - v / 2.5 * 1.25 * math.cos(x3) * math.tan(alpha))
    )
    assert np.sign(exact_a[0, 2]) != np.sign(a_matrix[0, 2])


def test_wrap_angle_maps_into_half_open_interval():
    angles = np.array([0.0, math.pi, -math.pi, 3 * math.pi, 10.0, -10.0])
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
