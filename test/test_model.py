# SPDX-License-Identifier: Apache-2.0
"""The vehicle model: kinematics, exact Jacobians, discretisations, the study's matrices."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mpc_tracker.control.model import (
    VehicleGeometry,
    constant_input_trajectory,
    dynamics,
    euler_linearization,
    euler_step,
    heading_rate,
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


def exact_rk4_reference(state, control, geometry, duration):
    """The model integrated by scipy far more accurately than one RK4 step."""
    solution = solve_ivp(lambda _t, x: dynamics(x, control, geometry), (0.0, duration), state,
                         method="DOP853", rtol=1e-13, atol=1e-13)
    return solution.y[:, -1]


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_rk4_step_has_the_fourth_order_accuracy_of_runge_kutta_against_scipy(geometry):
    state, control = np.array([1.0, -2.0, 2.5]), np.array([3.0, 0.45])
    errors = []
    for step in (0.2, 0.1):
        exact = exact_rk4_reference(state, control, geometry, step)
        errors.append(np.max(np.abs(rk4_step(state, control, geometry, step) - exact)))
    assert errors[1] < 1e-5
    # A local error of order dt^5: halving the step divides it by about 32.
    assert 20.0 < errors[0] / errors[1] < 45.0


def test_euler_step_is_one_forward_euler_step_of_the_dynamics():
    states, inputs = random_points(4, seed=5)
    geometry = GEOMETRIES[2]
    expected = states + 0.2 * dynamics(states, inputs, geometry)
    np.testing.assert_allclose(euler_step(states, inputs, geometry, 0.2), expected, atol=1e-12)


def test_heading_rate_is_speed_times_tan_steering_over_the_wheelbase():
    inputs = np.array([[2.0, 0.3], [1.0, -0.2], [0.0, 0.5]])
    expected = inputs[:, 0] * np.tan(inputs[:, 1]) / 4.0
    np.testing.assert_allclose(heading_rate(inputs, GEOMETRIES[2]), expected, rtol=1e-15)


def test_geometry_from_parameters_reads_wheelbase_and_both_antenna_offsets():
    values = {"wheelbase": 2.7, "gps_offset_forward": 1.1, "gps_offset_left": -0.2, "x": 1}
    assert VehicleGeometry.from_parameters(values) == VehicleGeometry(2.7, 1.1, -0.2)


@pytest.mark.parametrize("angle", [3 * math.pi, -math.pi, 7.5, -7.5, np.float64(4.0)])
def test_wrap_angle_of_a_single_float_agrees_with_the_array_form(angle):
    wrapped = wrap_angle(angle)
    assert -math.pi <= wrapped < math.pi
    assert wrapped == pytest.approx(float(wrap_angle(np.array([angle]))[0]), abs=1e-12)
    assert math.cos(wrapped) == pytest.approx(math.cos(angle), abs=1e-12)


def test_study_matrices_are_the_small_angle_euler_jacobian_but_for_the_sign_slip():
    """At angles near zero every printed entry matches the exact Euler matrices, except
    that the (1,3) entry carries +v phi dt where the Jacobian has -v phi dt."""
    states = np.array([[0.0, 0.0, 1e-3], [5.0, -3.0, -2e-3]])
    inputs = np.array([[0.8, 1.5e-3], [1.6, -1e-3]])
    dt = 0.1
    study_a, study_b = study_linearization(states, inputs, dt)
    _, exact_a, exact_b = euler_linearization(states, inputs, VehicleGeometry(), dt)
    np.testing.assert_allclose(study_b, exact_b, atol=1e-5 * dt)  # angles squared
    slip = np.zeros_like(study_a)
    slip[:, 0, 2] = 2.0 * inputs[:, 0] * states[:, 2] * dt
    np.testing.assert_allclose(study_a - slip, exact_a, atol=1e-5 * dt)


@pytest.mark.parametrize("geometry", GEOMETRIES)
def test_constant_input_trajectory_without_steering_is_a_straight_line(geometry):
    initial = np.array([1.0, 2.0, 0.6])
    times = np.array([0.0, 1.0, 4.0])
    states = constant_input_trajectory(initial, np.array([1.5, 0.0]), times, geometry)
    direction = np.array([math.cos(0.6), math.sin(0.6)])
    np.testing.assert_allclose(states[:, :2], initial[:2] + 1.5 * times[:, None] * direction,
                               atol=1e-12)
    np.testing.assert_allclose(states[:, 2], 0.6)
