# SPDX-License-Identifier: Apache-2.0
"""The same MPC written the way common Python examples write it: cvxpy, rebuilt every step.

A baseline for ``mpc-tracker bench``, not part of the package (cvxpy is a benchmark-only
dependency, see requirements-bench.txt). It is the QP of :class:`mpc_tracker.control.mpc.LtvMpc` -
same linearisation, weights, bounds and rate limits, same solver (OSQP) and tolerance - but
stated as in the usual teaching code: variables for the absolute states and inputs, a loop
over the horizon that adds ``quad_form`` terms and constraints, and a new ``cp.Problem``
that cvxpy canonicalises again at every step. Only the problem formulation differs, so the
commands agree with ours to the solver tolerance and the time difference is the rebuilding.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from mpc_tracker.control.model import euler_linearization, rk4_linearization, wrap_angle
from mpc_tracker.control.mpc import MpcSettings


@dataclass(frozen=True)
class CvxpyStep:
    """One step of the cvxpy formulation and where its time went."""

    command: np.ndarray  # [v (m/s), alpha (rad)]
    status: str
    total_s: float  # build + canonicalise + solve + extract
    solver_s: float  # the solver's own time, as cvxpy reports it


def cvxpy_step(
    settings: MpcSettings,
    state: np.ndarray,
    reference_states: np.ndarray,
    reference_inputs: np.ndarray,
    previous_command: np.ndarray | None,
    elapsed_since_previous: float | None = None,
) -> CvxpyStep:
    """Command for ``state`` tracking the reference horizon, with the problem built from scratch."""
    if settings.model != "exact":
        raise ValueError("the cvxpy baseline implements the exact model only")
    started = time.perf_counter()
    n = settings.horizon_steps
    lower_input, upper_input = settings.input_lower, settings.input_upper
    ref_states = np.array(reference_states, dtype=float)
    ref_states[:, 2] = np.unwrap(ref_states[:, 2])
    ref_inputs = np.asarray(reference_inputs, dtype=float)
    if previous_command is None:
        previous = ref_inputs[0].clip(lower_input, upper_input)
        first_window = np.full(2, np.inf)
    else:
        previous = np.clip(previous_command, lower_input, upper_input)
        elapsed = elapsed_since_previous or settings.step_time
        first_window = settings.input_rate_limit * max(elapsed, 1e-3)
    step_window = settings.input_rate_limit * settings.step_time
    linearize = rk4_linearization if settings.discretization == "rk4" else euler_linearization
    next_states, a_matrices, b_matrices = linearize(
        ref_states[:-1], ref_inputs, settings.geometry, settings.step_time
    )
    start = np.array(state, dtype=float)
    start[2] = ref_states[0, 2] + wrap_angle(start[2] - ref_states[0, 2])

    q = np.diag(settings.state_weights)
    q_terminal = np.diag(settings.terminal_weights)
    r = np.diag(settings.input_weights)
    r_rate = np.diag(settings.input_rate_weights)
    x = cp.Variable((n + 1, 3))
    u = cp.Variable((n, 2))
    cost = 0.0
    constraints = [x[0] == start]
    for k in range(n):
        # Affine model around the reference: x+ = A x + B u + c.
        offset = next_states[k] - a_matrices[k] @ ref_states[k] - b_matrices[k] @ ref_inputs[k]
        constraints.append(x[k + 1] == a_matrices[k] @ x[k] + b_matrices[k] @ u[k] + offset)
        constraints += [u[k] >= lower_input, u[k] <= upper_input]
        previous_input = previous if k == 0 else u[k - 1]
        window = first_window if k == 0 else step_window
        if np.all(np.isfinite(window)):
            constraints.append(cp.abs(u[k] - previous_input) <= window)
        if k > 0:
            cost += cp.quad_form(x[k] - ref_states[k], q)
        cost += cp.quad_form(u[k] - ref_inputs[k], r)
        cost += cp.quad_form(u[k] - previous_input, r_rate)
    cost += cp.quad_form(x[n] - ref_states[n], q_terminal)
    problem = cp.Problem(cp.Minimize(cost), constraints)
    problem.solve(
        solver=cp.OSQP,
        eps_abs=settings.solver_tolerance,
        eps_rel=settings.solver_tolerance,
        max_iter=settings.solver_max_iterations,
        polishing=False,
    )
    if u.value is None:
        command = np.array([0.0, previous[1]])
    else:
        command = np.clip(u.value[0], lower_input, upper_input)
        command = np.clip(command, previous - first_window, previous + first_window)
    return CvxpyStep(
        command=command,
        status=str(problem.status),
        total_s=time.perf_counter() - started,
        solver_s=float(problem.solver_stats.solve_time or 0.0),
    )
