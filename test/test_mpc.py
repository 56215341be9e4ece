# SPDX-License-Identifier: Apache-2.0
"""The LTV-MPC QP on real OSQP: its solution, its limits, its fallbacks."""

import math

import numpy as np
import pytest
from scipy.optimize import nnls

from mpc_tracker.control.model import (
    VehicleGeometry,
    dynamics,
    euler_linearization,
    rk4_linearization,
    study_linearization,
    wrap_angle,
)
from mpc_tracker.control.mpc import LtvMpc, MpcSettings, MpcStatus
from mpc_tracker.control.reference import ReferenceRobot
from mpc_tracker.control.speed_limit import SpeedCap
from mpc_tracker.params import WEIGHT_LIMIT, defaults

SETTINGS = MpcSettings.from_parameters(dict(horizon_steps=10, solver_tolerance=1e-9))
REFERENCE = ReferenceRobot(np.array([-1.0, -1.0, 5.0]), np.array([0.5, math.pi / 9]),
                           VehicleGeometry())


# A QP solution meets its constraints to OSQP's tolerance (1e-9 in SETTINGS), not exactly.
FEASIBILITY = 1e-6


def horizon(settings: MpcSettings = SETTINGS, time: float = 0.0):
    return REFERENCE.horizon(time, None, settings.horizon_steps, settings.step_time)


def condensed_problem(settings, state, ref_states, ref_inputs, previous, rate_weights=None):
    """The same cost over w = u - u_r alone, built from scratch in condensed form.

    Returns (H, g, D, d): cost w'Hw + 2g'w (+ const.), input rates D w + d (d_0 = u_r,0 -
    u_prev, d_k = u_r,k - u_r,k-1). ``rate_weights`` (N, 2): each step's rate weights
    (default: the settings' at every step).
    """
    n = settings.horizon_steps
    next_states, a_k, b_k = rk4_linearization(ref_states[:-1], ref_inputs, settings.geometry,
                                              settings.step_time)
    residual = next_states - ref_states[1:]
    e0 = state - ref_states[0]
    e0[2] = wrap_angle(e0[2])
    # Stack e_1..e_N = Phi e0 + Gamma w + rho.
    phi = np.zeros((3 * n, 3))
    gamma = np.zeros((3 * n, 2 * n))
    rho = np.zeros(3 * n)
    transition, offset = np.eye(3), np.zeros(3)
    for k in range(n):
        transition = a_k[k] @ transition
        offset = a_k[k] @ offset + residual[k]
        phi[3 * k:3 * k + 3] = transition
        rho[3 * k:3 * k + 3] = offset
        for j in range(k + 1):
            block = b_k[j]
            for m in range(j + 1, k + 1):
                block = a_k[m] @ block
            gamma[3 * k:3 * k + 3, 2 * j:2 * j + 2] = block
    q_bar = np.diag(np.r_[np.tile(settings.state_weights, n - 1), settings.terminal_weights])
    r_bar = np.diag(np.tile(settings.input_weights, n))
    diff = np.eye(2 * n) - np.eye(2 * n, k=-2)
    steps = np.diff(np.vstack((previous, ref_inputs)), axis=0).ravel()
    if rate_weights is None:
        rate_weights = np.tile(settings.input_rate_weights, (n, 1))
    s_bar = np.diag(np.ravel(rate_weights))
    free = phi @ e0 + rho
    hessian = gamma.T @ q_bar @ gamma + r_bar + diff.T @ s_bar @ diff
    gradient = gamma.T @ q_bar @ free + diff.T @ s_bar @ steps
    return hessian, gradient, diff, steps


def condensed_solution(settings, state, ref_states, ref_inputs, previous, rate_weights=None):
    """Unconstrained optimum of the condensed problem, as applied inputs (N, 2)."""
    hessian, gradient, _, _ = condensed_problem(settings, state, ref_states, ref_inputs,
                                                previous, rate_weights)
    return np.linalg.solve(hessian, -gradient).reshape(-1, 2) + ref_inputs


def optimality_gap(settings, state, ref_states, ref_inputs, previous, elapsed, plan):
    """How far ``plan`` is from optimal for the condensed problem with bounds and rate limits.

    Returns (largest constraint excess, KKT stationarity residual relative to the gradient,
    number of active constraints). The plan is optimal when some multipliers >= 0 on its
    active constraints cancel the cost's gradient (scipy's NNLS finds the best ones).
    """
    hessian, gradient, diff, steps = condensed_problem(settings, state, ref_states,
                                                       ref_inputs, previous)
    n = settings.horizon_steps
    w = (plan - ref_inputs).ravel()
    windows = np.tile(settings.input_rate_limit * settings.step_time, n)
    windows[:2] = settings.input_rate_limit * elapsed
    identity = np.eye(2 * n)
    # Rows of C w <= c: upper bounds, lower bounds, rates up, rates down.
    matrix = np.vstack((identity, -identity, diff, -diff))
    limits = np.concatenate((np.tile(settings.input_upper, n) - ref_inputs.ravel(),
                             ref_inputs.ravel() - np.tile(settings.input_lower, n),
                             windows - steps, windows + steps))
    slack = limits - matrix @ w
    active = slack <= 1e-6
    cost_gradient = 2.0 * (hessian @ w + gradient)
    _, residual = nnls(matrix[active].T, -cost_gradient) if active.any() else (
        None, float(np.linalg.norm(cost_gradient)))
    return float(-slack.min()), residual / (1.0 + np.linalg.norm(cost_gradient)), int(
        active.sum())


def rate_excess(plan, previous, first_window, settings):
    """How far (>0) a plan's input changes exceed the rate limits; <= 0 when within."""
    changes = np.abs(np.diff(np.vstack((previous, plan)), axis=0))
    windows = np.tile(settings.input_rate_limit * settings.step_time, (len(plan), 1))
    windows[0] = first_window
    return float(np.max(changes - windows))


def test_plan_equals_an_independent_condensed_solution_when_no_limit_is_active():
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state = ref.states[0] + np.array([0.02, -0.03, 0.01])
    previous = ref.inputs[0] + np.array([0.01, -0.005])
    result = mpc.solve(state, ref.states, ref.inputs, previous)
    assert result.status is MpcStatus.SOLVED
    expected = condensed_solution(SETTINGS, state, ref.states, ref.inputs, previous)
    np.testing.assert_allclose(result.predicted_inputs, expected, atol=1e-5)


def lateral_jerk_rate_weights(settings, reference_speeds):
    """Each step's rate weights with the lateral jerk (v^2 d_alpha / (L dt))^2 weighted."""
    weights = np.tile(settings.input_rate_weights, (len(reference_speeds), 1))
    jerk_per_steering_step = reference_speeds ** 2 / (settings.geometry.wheelbase
                                                      * settings.step_time)
    weights[:, 1] += settings.lateral_jerk_weight * jerk_per_steering_step ** 2
    return weights


# A car whose limits stay inactive at 12 m/s (the condensed solution knows no limits).
FAST_CAR = dict(horizon_steps=10, solver_tolerance=1e-9, speed_limit=30.0,
                reverse_speed_limit=30.0, acceleration_limit=30.0, steering_rate_limit=5.0)


def accelerating_reference(settings, direction=1.0):
    """A tightening turn whose speed grows from 2 to 12 m/s over the horizon (the weights
    vary), forward or (``direction`` -1) in reverse; the steering's reference steps are not 0,
    so q's pull on each step's neighbours counts."""
    n = settings.horizon_steps
    speeds = direction * np.linspace(2.0, 12.0, n)
    inputs = np.column_stack([speeds, np.linspace(0.0, 0.1, n)])
    states = np.zeros((n + 1, 3))
    for k in range(n):  # Euler steps: not the model's RK4 trajectory, the residual covers it
        states[k + 1] = states[k] + settings.step_time * dynamics(states[k], inputs[k],
                                                                  settings.geometry)
    return states, inputs


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_the_lateral_jerk_weight_gives_the_plan_of_an_independent_qp_with_speed_grown_weights(
        direction):
    """Each step's steering rate weight grows by weight v_k^4 / (L dt)^2, in P and in q alike,
    forward and in reverse."""
    settings = MpcSettings.from_parameters(dict(FAST_CAR, lateral_jerk_weight=2e-4))
    mpc = LtvMpc(settings)
    mpc.set_direction(int(direction))
    states, inputs = accelerating_reference(settings, direction)
    state = states[0] + np.array([0.03, -0.05, 0.02])
    previous = inputs[0] + np.array([0.01, -0.004])
    weights = lateral_jerk_rate_weights(settings, inputs[:, 0])
    assert weights[-1, 1] > 50.0 * weights[0, 1]  # the weights do vary along the horizon
    for _ in range(2):  # the second solve rewrites the numbers written by the first
        result = mpc.solve(state, states, inputs, previous)
        assert result.status is MpcStatus.SOLVED
        expected = condensed_solution(settings, state, states, inputs, previous, weights)
        np.testing.assert_allclose(result.predicted_inputs, expected, atol=1e-5)
    unweighted = condensed_solution(MpcSettings.from_parameters(FAST_CAR), state, states,
                                    inputs, previous)
    assert np.abs(unweighted - expected).max() > 1e-3  # the test can tell them apart


def test_the_lateral_jerk_weight_damps_the_steering_at_speed_and_not_at_walking_pace():
    plain = MpcSettings.from_parameters(FAST_CAR)
    damped = MpcSettings.from_parameters(dict(FAST_CAR, lateral_jerk_weight=2e-4))
    first_steps = {}
    for speed in (1.0, 12.0):
        reference = ReferenceRobot(np.zeros(3), np.array([speed, 0.0]), VehicleGeometry())
        ref = reference.horizon(0.0, None, 10, 0.1)
        state = ref.states[0] + np.array([0.0, 0.05, 0.0])  # 5 cm left of the path
        first_steps[speed] = [abs(LtvMpc(s).solve(state, ref.states, ref.inputs,
                                                  ref.inputs[0]).command[1])
                              for s in (plain, damped)]
    walking, fast = first_steps[1.0], first_steps[12.0]
    assert walking[1] == pytest.approx(walking[0], rel=0.01)
    assert fast[1] < 0.5 * fast[0]


def test_under_a_speed_limit_the_lateral_jerk_weight_damps_the_speed_driven_not_the_reference():
    """A 1 m/s limit of the stack under a 12 m/s reference is steered as at 1 m/s."""
    plain = MpcSettings.from_parameters(FAST_CAR)
    damped = MpcSettings.from_parameters(dict(FAST_CAR, lateral_jerk_weight=2e-4))
    reference = ReferenceRobot(np.zeros(3), np.array([12.0, 0.0]), VehicleGeometry())
    ref = reference.horizon(0.0, None, 10, 0.1)
    state = ref.states[0] + np.array([0.0, 0.05, 0.0])
    limit, previous = np.full(10, 1.0), np.array([1.0, 0.0])  # already held to the limit
    commands = [LtvMpc(s).solve(state, ref.states, ref.inputs, previous,
                                speed_bounds=limit).command for s in (plain, damped)]
    assert commands[0][0] <= 1.0 + 1e-6  # the limit holds the speed
    assert abs(commands[0][1]) > 1e-3  # the offset is steered against
    assert commands[1][1] == pytest.approx(commands[0][1], rel=0.01)


def test_the_lateral_jerk_weights_stop_at_the_schemas_top_rate_weight():
    """At the range's top, 40 m/s and a 10 ms step the term would be 4e7: OSQP gets <= 1e6."""
    settings = MpcSettings.from_parameters(dict(
        FAST_CAR, lateral_jerk_weight=1e-2, step_time=0.01, speed_limit=45.0))
    mpc = LtvMpc(settings)
    given = []
    solve = mpc._solver.solve
    mpc._solver.solve = lambda *numbers: given.append(numbers[4]) or solve(*numbers)
    reference = ReferenceRobot(np.zeros(3), np.array([40.0, 0.0]), VehicleGeometry())
    ref = reference.horizon(0.0, None, 10, 0.01)
    result = mpc.solve(ref.states[0] + np.array([0.0, 0.05, 0.0]), ref.states, ref.inputs,
                       ref.inputs[0])
    assert result.status is MpcStatus.SOLVED
    # P = 2 W: a steering input's diagonal holds twice the weights of its two rate terms.
    assert 2e6 <= given[0].max() <= 4.0 * WEIGHT_LIMIT + 1.0


def test_zero_error_gives_the_reference_input_and_the_reference_prediction():
    mpc = LtvMpc(SETTINGS)
    ref = horizon(time=3.0)
    result = mpc.solve(ref.states[0], ref.states, ref.inputs, ref.inputs[0])
    np.testing.assert_allclose(result.command, ref.inputs[0], atol=1e-7)
    np.testing.assert_allclose(result.predicted_states, ref.states, atol=1e-7)
    # Timings for diagnostics: OSQP's part of the whole step.
    assert 0.0 < result.solve_time_s <= result.compute_time_s < 1.0


@pytest.mark.parametrize("heading", [0.0, 3.0, -3.1, 12.0, -40.0])
def test_applied_inputs_stay_within_bounds_and_rates_for_large_errors(heading):
    settings = MpcSettings.from_parameters(dict(horizon_steps=15))
    mpc = LtvMpc(settings)
    ref = REFERENCE.horizon(0.0, None, 15, settings.step_time)
    state = ref.states[0] + np.array([1.0, 1.0, 0.0])
    state[2] = heading
    previous = np.array([0.4, 0.1])
    result = mpc.solve(state, ref.states, ref.inputs, previous, elapsed_since_previous=0.1)
    assert not result.status.is_fallback
    tolerance = 10.0 * settings.solver_tolerance
    for plan in (result.raw_inputs, result.predicted_inputs):
        assert np.all(plan >= settings.input_lower - tolerance)
        assert np.all(plan <= settings.input_upper + tolerance)
        first_window = settings.input_rate_limit * 0.1
        assert rate_excess(plan, previous, first_window, settings) <= tolerance


def test_bounds_are_on_the_applied_input_not_on_the_deviation():
    """The study bounded u - u_r; then the steering could reach u_r + 30 deg."""
    settings = MpcSettings.from_parameters(dict(horizon_steps=10, steering_rate_limit=100.0,
                                                solver_tolerance=1e-9))
    mpc = LtvMpc(settings)
    ref = horizon(settings)
    # Far to the right of a left-turning reference: wants far more than 30 deg.
    state = ref.states[0] + np.array([2.0, -3.0, -0.8])
    result = mpc.solve(state, ref.states, ref.inputs, None)
    raw = result.raw_inputs
    # On the QP's own solution, before the controller clips it: the limit holds and binds.
    assert np.all(raw <= settings.input_upper + FEASIBILITY)
    assert np.all(raw >= settings.input_lower - FEASIBILITY)
    assert raw[0, 1] == pytest.approx(settings.steering_limit, abs=FEASIBILITY)
    assert result.command[1] == pytest.approx(settings.steering_limit, abs=FEASIBILITY)


def test_the_qp_solution_keeps_every_rate_limit_from_the_previous_command():
    settings = MpcSettings.from_parameters(dict(horizon_steps=10, solver_tolerance=1e-9))
    mpc = LtvMpc(settings)
    ref = horizon(settings)
    state = ref.states[0] + np.array([0.5, -0.8, 0.3])
    previous, elapsed = np.array([1.2, -0.1]), 0.05
    result = mpc.solve(state, ref.states, ref.inputs, previous, elapsed)
    assert result.status is MpcStatus.SOLVED
    first_window = settings.input_rate_limit * elapsed
    assert rate_excess(result.raw_inputs, previous, first_window, settings) <= FEASIBILITY
    # The limits bind: the unconstrained optimum would move faster.
    free = condensed_solution(settings, state, ref.states, ref.inputs, previous)
    assert rate_excess(free, previous, first_window, settings) > 0.01


@pytest.mark.parametrize("horizon_steps", [1, 2, 10, 40])  # 40: the sparse input map
@pytest.mark.parametrize("with_previous", [True, False])
def test_the_constrained_plan_is_optimal_for_an_independently_built_condensed_qp(
    horizon_steps, with_previous
):
    settings = MpcSettings.from_parameters(dict(
        horizon_steps=horizon_steps, input_rate_weights=(0.3, 1.7), solver_tolerance=1e-10,
        solver_max_iterations=100000))
    mpc = LtvMpc(settings)
    ref = horizon(settings, time=1.0)
    state = ref.states[0] + np.array([0.4, -0.6, 0.25])
    if with_previous:
        previous, elapsed = np.array([1.0, -0.15]), 0.07
        result = mpc.solve(state, ref.states, ref.inputs, previous, elapsed)
    else:  # no previous command: the first input may jump, the later ones may not
        previous, elapsed = ref.inputs[0], 1e6
        result = mpc.solve(state, ref.states, ref.inputs, None)
    assert result.status is MpcStatus.SOLVED
    excess, stationarity, active = optimality_gap(settings, state, ref.states, ref.inputs,
                                                  previous, elapsed, result.raw_inputs)
    assert excess <= FEASIBILITY
    assert stationarity <= 1e-6
    assert active > 0  # limits bind: not the unconstrained optimum in disguise


@pytest.mark.parametrize(
    "broken",
    ["state_nan", "state_inf", "reference_nan", "reference_shape", "previous_nan"],
)
def test_bad_numbers_give_a_stop_with_a_reason_never_an_exception(broken):
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state, states, inputs = ref.states[0].copy(), ref.states.copy(), ref.inputs.copy()
    previous = np.array([0.5, 0.2])
    if broken == "state_nan":
        state[0] = np.nan
    elif broken == "state_inf":
        state[2] = np.inf
    elif broken == "reference_nan":
        states[4, 1] = np.nan
    elif broken == "reference_shape":
        states = states[:-2]
    else:
        previous = np.array([np.nan, 0.0])
    result = mpc.solve(state, states, inputs, previous)
    assert result.status is MpcStatus.INVALID_INPUT
    assert result.command[0] == 0.0
    assert result.message


def test_solver_failure_shifts_the_previous_plan_then_stops():
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state = ref.states[0] + np.array([0.3, -0.2, 0.1])
    good = mpc.solve(state, ref.states, ref.inputs, ref.inputs[0])
    assert good.status is MpcStatus.SOLVED
    # Real OSQP, starved of iterations on a changed problem: it reports failure.
    mpc._solver.update_settings(max_iter=10, eps_abs=1e-12, eps_rel=1e-12)
    commands = []
    applied = good.command
    for k in range(1, SETTINGS.horizon_steps + 1):
        result = mpc.solve(state + 0.05 * k, ref.states, ref.inputs, applied,
                           elapsed_since_previous=SETTINGS.step_time)
        assert "maximum iterations" in result.solver_status
        commands.append((result.status, result.command))
        applied = result.command
    for k, (status, command) in enumerate(commands[:-1], start=1):
        assert status is MpcStatus.FALLBACK_SHIFTED
        np.testing.assert_allclose(command, good.predicted_inputs[k])
    status, command = commands[-1]
    assert status is MpcStatus.FALLBACK_STOP
    assert command[0] == 0.0


def test_first_failure_without_a_plan_stops():
    settings = MpcSettings.from_parameters(dict(horizon_steps=10, solver_max_iterations=10,
                                                solver_tolerance=1e-9))
    mpc = LtvMpc(settings)
    ref = horizon(settings)
    result = mpc.solve(ref.states[0] + 0.5, ref.states, ref.inputs, np.array([0.5, 0.1]))
    assert result.status is MpcStatus.FALLBACK_STOP
    assert result.command.tolist() == [0.0, 0.1]


@pytest.mark.parametrize(
    ("model", "discretization"), [("exact", "rk4"), ("exact", "euler"), ("study", "rk4")]
)
def test_each_steps_prediction_obeys_that_steps_linearised_model(model, discretization):
    """What OSQP solved with: the dynamics it holds after every update are this step's."""
    settings = MpcSettings.from_parameters(dict(horizon_steps=8, model=model,
                                                discretization=discretization,
                                                solver_tolerance=1e-10))
    mpc = LtvMpc(settings)
    dt = settings.step_time
    for time, offset in [(0.0, [0.3, -0.2, 0.1]), (7.0, [-0.5, 0.4, -0.3]),
                         (19.0, [0.1, 0.6, 0.4])]:
        ref = horizon(settings, time=time)
        # Not a trajectory of the model: the residual F(x_r,k, u_r,k) - x_r,k+1 matters.
        states = ref.states + 0.02 * np.sin(np.arange(9.0) + time)[:, None]
        result = mpc.solve(states[0] + np.array(offset), states, ref.inputs, ref.inputs[0])
        assert result.status is MpcStatus.SOLVED
        errors = result.predicted_states - states
        deviations = result.raw_inputs - ref.inputs
        if model == "study":
            a_k, b_k = study_linearization(states[:-1], ref.inputs, dt)
            residual = np.zeros((settings.horizon_steps, 3))
        else:
            linearize = rk4_linearization if discretization == "rk4" else euler_linearization
            next_states, a_k, b_k = linearize(states[:-1], ref.inputs, settings.geometry, dt)
            residual = next_states - states[1:]
            assert np.abs(residual).max() > 0.01
        predicted = (np.einsum("kij,kj->ki", a_k, errors[:-1])
                     + np.einsum("kij,kj->ki", b_k, deviations) + residual)
        np.testing.assert_allclose(errors[1:], predicted, atol=1e-7)
        np.testing.assert_allclose(errors[0], np.array(offset), atol=1e-7)


def test_public_osqp_calls_give_the_same_plan_as_the_extension_calls():
    """Other osqp versions lack the extension object; the public API must then be used."""
    ref = horizon()
    state = ref.states[0] + np.array([0.3, -0.2, 0.1])
    fast, public = LtvMpc(SETTINGS), LtvMpc(SETTINGS)
    public._solver.core = None
    for _ in range(3):
        expected = fast.solve(state, ref.states, ref.inputs, ref.inputs[0])
        result = public.solve(state, ref.states, ref.inputs, ref.inputs[0])
        assert result.status is expected.status
        np.testing.assert_allclose(result.predicted_inputs, expected.predicted_inputs, atol=1e-9)


def test_public_osqp_calls_rewrite_the_lateral_jerk_weights_as_the_extension_calls_do():
    settings = MpcSettings.from_parameters(dict(FAST_CAR, lateral_jerk_weight=2e-4))
    states, inputs = accelerating_reference(settings)
    fast, public = LtvMpc(settings), LtvMpc(settings)
    public._solver.core = None
    previous = inputs[0] + np.array([0.02, -0.01])  # the first rate term is not 0 either
    for offset in (0.05, -0.03, 0.08):  # each solve rewrites P's numbers
        state = states[0] + np.array([0.0, offset, 0.01])
        expected = fast.solve(state, states, inputs, previous)
        result = public.solve(state, states, inputs, previous)
        assert result.status is expected.status is MpcStatus.SOLVED
        np.testing.assert_allclose(result.predicted_inputs, expected.predicted_inputs, atol=1e-9)
        condensed = condensed_solution(settings, state, states, inputs, previous,
                                       lateral_jerk_rate_weights(settings, inputs[:, 0]))
        np.testing.assert_allclose(result.predicted_inputs, condensed, atol=1e-5)


@pytest.mark.parametrize("previous", [np.array([0.5]), np.zeros(3), np.float64(0.3)])
def test_malformed_previous_command_is_a_stop_not_an_exception(previous):
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    result = mpc.solve(ref.states[0], ref.states, ref.inputs, previous)
    assert result.status is MpcStatus.INVALID_INPUT
    assert result.command.tolist() == [0.0, 0.0]


def test_fallback_plan_respects_the_rate_limits_from_the_last_command():
    """A plan made before a stop must not jump the speed back when the solver fails."""
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state = ref.states[0] + np.array([0.3, -0.2, 0.1])
    good = mpc.solve(state, ref.states, ref.inputs, ref.inputs[0])
    assert good.command[0] > SETTINGS.acceleration_limit * 0.1 + 0.05  # more than one step allows
    mpc._solver.update_settings(max_iter=10, eps_abs=1e-12, eps_rel=1e-12)
    stopped = np.array([0.0, good.command[1]])
    result = mpc.solve(state + 0.05, ref.states, ref.inputs, stopped, elapsed_since_previous=0.1)
    assert result.status is MpcStatus.FALLBACK_SHIFTED
    assert result.command[0] <= SETTINGS.acceleration_limit * 0.1 + 1e-12


@pytest.mark.parametrize("elapsed", [math.nan, math.inf, -0.1])
def test_a_bad_time_since_the_previous_command_stops_with_a_reason(elapsed):
    reference = horizon()
    result = LtvMpc(SETTINGS).solve(reference.states[0], reference.states, reference.inputs,
                                    np.array([0.5, 0.1]), elapsed)
    assert result.status is MpcStatus.INVALID_INPUT
    assert "time since the previous command" in result.message
    assert np.all(np.isfinite(result.command)) and result.command[0] == 0.0


def test_the_qp_bounds_and_linear_cost_are_the_formulas_of_the_rate_and_input_limits():
    """Independent of input_numbers: the numbers solve() gave OSQP, from the formulas."""
    settings = MpcSettings.from_parameters(dict(horizon_steps=6, input_rate_weights=(0.3, 1.7)))
    controller = LtvMpc(settings)
    reference = horizon(settings)
    previous, elapsed = np.array([0.4, 0.05]), 0.07
    controller.solve(reference.states[0], reference.states, reference.inputs, previous, elapsed)
    qp = controller.current_qp()
    n, first = settings.horizon_steps, 3 * (settings.horizon_steps + 1)
    u_r = reference.inputs
    steps = np.diff(np.vstack((previous, u_r)), axis=0)  # d_k = u_r,k - u_r,k-1
    windows = np.tile(settings.input_rate_limit * settings.step_time, (n, 1))
    windows[0] = settings.input_rate_limit * elapsed
    bounds = slice(first, first + 2 * n)
    rates = slice(first + 2 * n, first + 4 * n)
    np.testing.assert_allclose(qp.lower[bounds], (settings.input_lower - u_r).ravel())
    np.testing.assert_allclose(qp.upper[bounds], (settings.input_upper - u_r).ravel())
    np.testing.assert_allclose(qp.lower[rates], (-windows - steps).ravel(), atol=1e-15)
    np.testing.assert_allclose(qp.upper[rates], (windows - steps).ravel(), atol=1e-15)
    # The rate cost sum_k (w_k - w_k-1 + d_k)' S (.) is linear in w through 2 d_k' S (w_k -
    # w_k-1): q = 2 S (d_k - d_k+1), with d_N = 0.
    weights = np.array(settings.input_rate_weights)
    gradient = 2.0 * weights * (steps - np.vstack((steps[1:], np.zeros(2))))
    np.testing.assert_allclose(qp.linear_cost[first:], gradient.ravel(), atol=1e-15)
    np.testing.assert_array_equal(qp.linear_cost[:first], 0.0)


def test_a_fallback_plan_is_the_previous_plan_shifted_and_padded_with_its_last_input():
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state = ref.states[0] + np.array([0.3, -0.2, 0.1])
    good = mpc.solve(state, ref.states, ref.inputs, ref.inputs[0])
    mpc._solver.update_settings(max_iter=10, eps_abs=1e-12, eps_rel=1e-12)
    n = SETTINGS.horizon_steps
    applied = good.command
    for shift in (1, 2, 3):
        result = mpc.solve(state + 0.05 * shift, ref.states, ref.inputs, applied,
                           elapsed_since_previous=SETTINGS.step_time)
        assert result.status is MpcStatus.FALLBACK_SHIFTED
        expected = np.vstack((good.predicted_inputs[shift:],
                              np.repeat(good.predicted_inputs[-1:], shift, axis=0)))
        np.testing.assert_allclose(result.predicted_inputs[1:], expected[1:])
        assert result.predicted_states.shape == (n + 1, 3)
        assert np.isnan(result.predicted_states).all()
        assert result.raw_inputs is None  # nothing of this step's QP was used
        assert str(shift) in result.message and "maximum iterations" in result.message
        assert result.iterations == 10 and result.solve_time_s > 0.0
        assert 0.0 < result.compute_time_s < 1.0
        applied = result.command


@pytest.mark.parametrize("applied_speed", [0.0, 1.0])
def test_a_fallback_command_moves_from_the_applied_input_by_no_more_than_the_rate_window(
    applied_speed,
):
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state = ref.states[0] + np.array([0.3, -0.2, 0.1])
    good = mpc.solve(state, ref.states, ref.inputs, ref.inputs[0])
    mpc._solver.update_settings(max_iter=10, eps_abs=1e-12, eps_rel=1e-12)
    planned = good.predicted_inputs[1]
    assert 0.05 < planned[0] < 0.9  # farther than one window (0.04 m/s) from both
    applied = np.array([applied_speed, planned[1]])
    result = mpc.solve(state, ref.states, ref.inputs, applied, elapsed_since_previous=0.02)
    assert result.status is MpcStatus.FALLBACK_SHIFTED
    window = SETTINGS.input_rate_limit * 0.02
    toward_plan = np.sign(planned[0] - applied_speed)
    assert result.command[0] == pytest.approx(applied_speed + toward_plan * window[0])
    assert result.command[1] == pytest.approx(planned[1])


@pytest.mark.parametrize("steering", [0.9, -0.9])
def test_a_stop_holds_the_steering_but_within_the_steering_limit(steering):
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state = ref.states[0].copy()
    state[0] = np.nan
    result = mpc.solve(state, ref.states, ref.inputs, np.array([0.5, steering]))
    assert result.status is MpcStatus.INVALID_INPUT
    limit = math.copysign(SETTINGS.steering_limit, steering)
    assert result.command.tolist() == [0.0, limit]
    n = SETTINGS.horizon_steps
    np.testing.assert_array_equal(result.predicted_inputs, np.tile([0.0, limit], (n, 1)))
    assert result.predicted_states.shape == (n + 1, 3)
    assert np.isnan(result.predicted_states).all()
    assert result.solver_status == "not run" and result.raw_inputs is None
    assert result.iterations == 0 and result.solve_time_s == 0.0
    assert 0.0 <= result.compute_time_s < 1.0


def test_after_a_reset_a_failed_solve_stops_instead_of_replaying_the_old_plan():
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    state = ref.states[0] + np.array([0.3, -0.2, 0.1])
    mpc.solve(state, ref.states, ref.inputs, ref.inputs[0])
    mpc._solver.update_settings(max_iter=10, eps_abs=1e-12, eps_rel=1e-12)
    mpc.solve(state + 0.05, ref.states, ref.inputs, ref.inputs[0])
    mpc.reset()
    result = mpc.solve(state + 0.1, ref.states, ref.inputs, np.array([0.5, 0.1]))
    assert result.status is MpcStatus.FALLBACK_STOP
    assert result.command.tolist() == [0.0, 0.1]
    assert "maximum iterations" in result.message


def test_a_reference_whose_headings_wrap_at_pi_gives_the_plan_of_the_unwrapped_one():
    ref = horizon()
    continuous = ref.states.copy()
    continuous[:, 2] += math.pi - 0.03 - continuous[0, 2]  # turns left through pi
    wrapped_states = continuous.copy()
    wrapped_states[:, 2] = wrap_angle(continuous[:, 2])
    assert np.abs(np.diff(wrapped_states[:, 2])).max() > math.pi  # it does wrap
    state = continuous[0] + np.array([0.3, -0.2, 0.1 - 2.0 * math.pi])
    unwrapped = LtvMpc(SETTINGS).solve(state, continuous, ref.inputs, ref.inputs[0])
    wrapped = LtvMpc(SETTINGS).solve(state, wrapped_states, ref.inputs, ref.inputs[0])
    assert wrapped.status is MpcStatus.SOLVED
    np.testing.assert_allclose(wrapped.raw_inputs, unwrapped.raw_inputs, atol=1e-9)
    # Predicted headings run on continuously from the reference's first one.
    np.testing.assert_allclose(wrapped.predicted_states, unwrapped.predicted_states, atol=1e-9)


def test_no_time_since_the_previous_command_still_allows_a_millisecond_of_change():
    settings = MpcSettings.from_parameters(dict(horizon_steps=10, solver_tolerance=1e-9))
    ref = horizon(settings)
    state = ref.states[0] + np.array([0.5, -0.8, 0.3])
    previous = np.array([1.2, -0.1])
    result = LtvMpc(settings).solve(state, ref.states, ref.inputs, previous, 0.0)
    change = np.abs(result.raw_inputs[0] - previous)
    window = settings.input_rate_limit * 1e-3
    assert np.all(change <= window + FEASIBILITY)
    assert np.any(change >= window - FEASIBILITY)  # and it uses it


def test_settings_from_parameters_take_the_geometry_lists_as_tuples_and_ignore_other_names():
    values = {"wheelbase": 2.7, "gps_offset_forward": 1.0, "gps_offset_left": 0.2,
              "horizon_steps": 7, "state_weights": [1.0, 2.0, 3.0], "path_speed": 1.0}
    settings = MpcSettings.from_parameters(values)
    assert settings.geometry == VehicleGeometry(2.7, 1.0, 0.2)
    assert settings.horizon_steps == 7 and settings.state_weights == (1.0, 2.0, 3.0)
    # The schema's default kept.
    assert settings.terminal_weights == tuple(defaults()["terminal_weights"])
    hash(settings)  # frozen and hashable: lists would not be


def test_the_qp_given_to_osqp_is_a_copy_the_caller_cannot_change():
    mpc = LtvMpc(SETTINGS)
    ref = horizon()
    mpc.solve(ref.states[0], ref.states, ref.inputs, ref.inputs[0])
    qp = mpc.current_qp()
    qp.lower[:] = 7.0
    qp.constraint_matrix.data[:] = 7.0
    again = mpc.current_qp()
    assert not np.any(again.lower == 7.0) and not np.any(again.constraint_matrix.data == 7.0)
    assert again.cost_matrix.shape == (again.constraint_matrix.shape[1],) * 2


def test_numbers_osqp_refuses_give_no_solve_and_the_mpc_stops():
    """A P whose KKT matrix is not quasidefinite is refused by OSQP's update: no solution,
    a status saying so, and the MPC's fallback rather than the last step's answer."""
    settings = MpcSettings.from_parameters(dict(FAST_CAR, lateral_jerk_weight=2e-4))
    mpc = LtvMpc(settings)
    states, inputs = accelerating_reference(settings)
    assert mpc.solve(states[0], states, inputs, inputs[0]).status is MpcStatus.SOLVED
    qp = mpc.current_qp()
    answer = mpc._solver.solve(qp.linear_cost, qp.lower, qp.upper, qp.constraint_matrix.data,
                               -qp.cost_matrix.data)
    assert answer.status.startswith("update refused") and answer.solution is None
    solve = mpc._solver.solve
    mpc._solver.solve = lambda *numbers: solve(*numbers[:4], -numbers[4])
    result = mpc.solve(states[0], states, inputs, inputs[0])
    assert result.status not in (MpcStatus.SOLVED, MpcStatus.SOLVED_INACCURATE)
    assert result.solver_status.startswith("update refused")


@pytest.mark.parametrize("direction", [1, -1])
@pytest.mark.parametrize("target", [0.0, 0.3])
def test_every_qp_row_keeps_its_lower_end_below_its_upper_under_a_stack_speed_cap(direction,
                                                                                 target):
    """OSQP refuses vectors with some l > u and keeps the old ones: a cap must never cause it.

    The stack's cap (a stop, or a crawl) ramps down from the command at the acceleration
    limit, which the MPC's rate rows can follow (control_loop._limit_toward), either
    direction: the speed rows' ends are the direction's [0, cap], the rate rows' symmetric
    windows, and the QP is solved within the cap.
    """
    settings = MpcSettings.from_parameters(FAST_CAR)
    mpc = LtvMpc(settings)
    mpc.set_direction(direction)
    states, inputs = accelerating_reference(settings, float(direction))
    cap = SpeedCap(target, 0.0, abs(float(inputs[0, 0])), settings.acceleration_limit)
    bounds = cap.bounds(0.0, settings.horizon_steps, settings.step_time, settings.speed_limit)
    assert bounds is not None and bounds[-1] == target
    result = mpc.solve(states[0], states, inputs, inputs[0], speed_bounds=bounds)
    assert np.all(mpc._lower <= mpc._upper)
    assert result.solver_status == "solved"
    assert np.all(np.abs(result.predicted_inputs[:, 0]) <= bounds + 1e-6)
