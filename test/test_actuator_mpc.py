# SPDX-License-Identifier: Apache-2.0
"""The MPC that knows the vehicle: servo state, slip model, their exact Jacobians."""

from __future__ import annotations

import numpy as np
import pytest
from mpc_helpers import straight_line

from mpc_tracker.control.actuated_model import (
    ActuatedModel,
    actuated_matrices,
    actuated_step,
    slip_coefficients,
)
from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import VehicleGeometry, rk4_linearization
from mpc_tracker.control.mpc import LtvMpc, MpcSettings
from mpc_tracker.params import resolve
from mpc_tracker.sim.simulation import Plant, PlantOptions

GEOMETRY = VehicleGeometry(2.58, 1.25, 0.2)
MODELS = {
    "servo": ActuatedModel(GEOMETRY, steering_time_constant=0.08),
    "servo and slip": ActuatedModel(GEOMETRY, 0.08, 0.01, 0.0046, linear_steering=True),
    "slip, no servo": ActuatedModel(GEOMETRY, 0.0, -0.002, 0.005, linear_steering=True),
    "speed loop": ActuatedModel(GEOMETRY, 0.08, speed_time_constant=0.3),
    "speed loop, slip": ActuatedModel(GEOMETRY, 0.08, 0.01, 0.0046, linear_steering=True,
                                      speed_time_constant=0.4),
    "speed loop, no servo": ActuatedModel(GEOMETRY, 0.0, 0.01, 0.0046, speed_time_constant=0.2),
}


@pytest.mark.parametrize("direction", [1.0, -1.0])  # reversing: d(v |v|)/dv = 2 |v|
@pytest.mark.parametrize("name", MODELS)
def test_jacobians_of_the_actuated_step_match_finite_differences(name, direction):
    model = MODELS[name]
    state = np.array([1.0, 2.0, 0.7, 0.1, 6.1 * direction])[:model.state_size]
    control = np.array([7.0 * direction, 0.2])
    disturbance, dt, eps = np.array([0.03, -0.02]), 0.1, 1e-6
    _, a_matrix, b_matrix = actuated_matrices(model, state, control, dt, disturbance)

    def step(x, u):
        return actuated_step(model, x, u, dt, disturbance)

    a_numeric = np.column_stack([(step(state + eps * e, control) - step(state - eps * e, control))
                                 / (2 * eps) for e in np.eye(model.state_size)])
    b_numeric = np.column_stack([(step(state, control + eps * e) - step(state, control - eps * e))
                                 / (2 * eps) for e in np.eye(2)])
    assert np.abs(a_matrix - a_numeric).max() < 1e-7
    assert np.abs(b_matrix - b_numeric).max() < 1e-7


def test_without_servo_lag_or_slip_the_step_is_the_kinematic_rk4_step():
    model = ActuatedModel(GEOMETRY)
    state, control = np.array([1.0, 2.0, 0.7, 0.3]), np.array([5.0, -0.25])
    next_state, a_matrix, b_matrix = actuated_matrices(model, state, control, 0.1)
    kinematic, a_kinematic, b_kinematic = rk4_linearization(state[:3], control, GEOMETRY, 0.1)
    assert np.allclose(next_state[:3], kinematic, atol=1e-14)
    assert np.allclose(a_matrix[:3, :3], a_kinematic, atol=1e-14)
    assert np.allclose(b_matrix[:3], b_kinematic, atol=1e-14)
    assert next_state[3] == control[1]  # the wheels are where they were told


def test_the_servo_state_lags_the_command_by_its_time_constant():
    model = ActuatedModel(GEOMETRY, steering_time_constant=0.2)
    state = actuated_step(model, np.array([0.0, 0.0, 0.0, 0.0]), np.array([2.0, 0.1]), 0.2)
    assert state[3] == pytest.approx(0.1 * (1.0 - np.exp(-1.0)))


def test_the_speed_state_lags_the_commanded_speed_and_the_pose_moves_with_the_actual_speed():
    model = ActuatedModel(GEOMETRY, speed_time_constant=0.4)
    state = actuated_step(model, np.array([0.0, 0.0, 0.0, 0.0, 2.0]), np.array([4.0, 0.0]), 0.4)
    assert state[4] == pytest.approx(4.0 - 2.0 * np.exp(-1.0))
    # On a straight the antenna moves by the integral of the lagging speed, not 4 m/s x 0.4 s.
    moved = 4.0 * 0.4 - 2.0 * 0.4 * (1.0 - np.exp(-1.0))
    assert state[0] == pytest.approx(moved, rel=1e-3)  # RK4 quadrature of the lag, one step
    assert state[1] == state[2] == 0.0


def test_a_neutral_steer_car_has_no_understeer_and_slides_at_the_rear():
    understeer, slip = slip_coefficients(2.5, 1000.0, 1.25, 1e5, 1e5)
    assert understeer == pytest.approx(0.0)
    assert slip == pytest.approx(1000.0 * 1.25 / (1e5 * 2.5))


def _actuated_values(**extra):
    values = dict(wheelbase=2.58, steering_time_constant=0.08, speed_limit=10.0)
    values.update(extra)
    return resolve(values)


def test_the_actuated_qp_keeps_its_sparsity_and_solves_a_straight_line():
    settings = MpcSettings.from_parameters(_actuated_values(prediction_model="dynamic"))
    mpc = LtvMpc(settings)
    pattern = mpc.current_qp().constraint_matrix.indices.copy()
    n = settings.horizon_steps
    reference, inputs = straight_line(settings, 5.0)
    result = mpc.solve(np.array([0.0, 0.1, 0.0, 0.0]), reference, inputs, np.array([5.0, 0.0]))
    assert result.status.value == "solved"
    assert result.predicted_states.shape == (n + 1, 3)
    assert result.command[1] < 0.0  # steers back towards the line on the right
    assert np.array_equal(mpc.current_qp().constraint_matrix.indices, pattern)


def test_the_estimator_does_not_bias_the_pose_while_the_wheels_lag():
    geometry = VehicleGeometry(2.5, 1.25, 0.0)
    options = PlantOptions(steering_time_constant=0.3, steering_rate_limit=0.5)
    model = ActuatedModel(geometry, steering_time_constant=0.3, steering_rate_limit=0.5)
    errors = {}
    for name, with_model in (("kinematic", None), ("actuated", model)):
        plant = Plant(geometry, np.zeros(3), options, initial_speed=3.0)
        estimator = StateEstimator(geometry, 0.1, 0.0, 0.5, with_model)
        estimator.reset(np.array([3.0, 0.0]))
        worst = 0.0
        for k in range(40):
            time = 0.1 * k
            command = np.array([3.0, 0.4 * np.sin(0.8 * time)])
            estimate = estimator.estimate(time, plant.measure())
            worst = max(worst, float(np.hypot(*(estimate[:2] - plant.state[:2]))))
            estimator.record(time, command)
            plant.command(command)
            plant.advance(0.1)
        errors[name] = worst
    assert errors["actuated"] < 1e-3 < errors["kinematic"]
