# SPDX-License-Identifier: Apache-2.0
"""Linear time-varying MPC on the error model around a reference: the QP's layout.

The QP is the sparse (non-condensed) form: decision ``z = [e_0 .. e_N, w_0 .. w_{N-1}]`` with
state errors ``e_k = x_k - x_r,k`` (heading wrapped) and input deviations
``w_k = u_k - u_r,k``. Its sparsity never changes: each step writes new numbers into the
equality blocks and the bounds and warm-starts, so the per-step cost is a few vectorised
numpy calls plus the solver's own solve (:mod:`~mpc_tracker.control.qp_solver`: OSQP behind
a small interface). Bounds are on the applied input ``u = w + u_r`` (the study bounded
``w``, which lets the robot exceed its steering limit).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np
from scipy import sparse

from mpc_tracker.control.actuated_model import (
    ACTUATED_STATE_SIZE,
    SPEED_STATE_SIZE,
    ActuatedModel,
    actuated_linearization,
    adapt_reference,
)
from mpc_tracker.control.arrays import FloatArray, IntArray
from mpc_tracker.control.model import (
    INPUT_SIZE,
    STATE_SIZE,
    VehicleGeometry,
    euler_linearization,
    rk4_linearization_entries,
    study_linearization,
    wrap_angle,
)
from mpc_tracker.control.qp_solver import (
    INFINITY,
    OsqpSolver,
    QpAnswer,
    QpSolver,
    QuadraticProgram,
)
from mpc_tracker.params import WEIGHT_LIMIT, with_defaults


class MpcStatus(StrEnum):
    """What the controller did this step."""

    SOLVED = "solved"
    SOLVED_INACCURATE = "solved_inaccurate"
    FALLBACK_SHIFTED = "fallback_shifted"  # solver failed: previous plan, shifted
    FALLBACK_STOP = "fallback_stop"  # solver failed and no plan left: stop
    INVALID_INPUT = "invalid_input"  # NaN/Inf or malformed state or reference: stop

    @property
    def is_fallback(self) -> bool:
        """True when the command did not come from this step's QP solution."""
        return self not in (MpcStatus.SOLVED, MpcStatus.SOLVED_INACCURATE)


_ACCEPTED_STATUS = {"solved": MpcStatus.SOLVED, "solved inaccurate": MpcStatus.SOLVED_INACCURATE}


@dataclass(frozen=True)
class MpcSettings:
    """Everything the QP depends on; built from the parameter schema."""

    geometry: VehicleGeometry
    horizon_steps: int
    step_time: float
    speed_limit: float
    reverse_speed_limit: float
    steering_limit: float
    steering_rate_limit: float
    acceleration_limit: float
    state_weights: tuple[float, float, float]
    terminal_weights: tuple[float, float, float]
    input_weights: tuple[float, float]
    input_rate_weights: tuple[float, float]
    # (s^3/m)^2 per step: the steering's rate weight grows with the speed's fourth power.
    lateral_jerk_weight: float
    model: str
    discretization: str
    solver_max_iterations: int
    solver_tolerance: float
    # The vehicle beyond the kinematic model (servo lag, slip); None: the kinematic model.
    actuated: ActuatedModel | None
    # s, how fast the estimator learns the disturbance the MPC predicts (0: none).
    disturbance_time_constant: float
    # m/s: v0 of the lateral disturbance's regressor sign(v) (|v| + v0) w (StateEstimator).
    disturbance_turn_speed: float
    # The estimator's GPS filter at low speed: it averages over at least this distance (m),
    # for at most this long (s); see StateEstimator.filter_time_at.
    measurement_filter_distance: float
    measurement_filter_time_limit: float
    # m: the GPS noise at which the filter keeps its times (0: always); StateEstimator.
    measurement_filter_noise: float
    # rad: the heading noise at which its filter keeps its time (0: the position's scale).
    measurement_filter_heading_noise: float

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> MpcSettings:
        """Build from schema values; missing names take the schema's defaults.

        The defaults live in params.py only; names the MPC does not use are ignored.
        """
        values = with_defaults(values)
        geometry = VehicleGeometry.from_parameters(values)
        names = [name for name in cls.__dataclass_fields__
                 if name not in ("geometry", "actuated")]
        kwargs: dict[str, Any] = {  # schema values, typed by MpcSettings' fields
            name: tuple(values[name]) if isinstance(values[name], list) else values[name]
            for name in names
        }
        actuated = None
        if uses_actuated_model(values):
            actuated = ActuatedModel.from_parameters(values)
        return cls(geometry=geometry, actuated=actuated, **kwargs)

    @property
    def input_lower(self) -> FloatArray:
        """Smallest applied input [v (m/s), alpha (rad)]."""
        return np.array([0.0, -self.steering_limit])

    @property
    def input_upper(self) -> FloatArray:
        """Largest applied input [v (m/s), alpha (rad)]."""
        return np.array([self.speed_limit, self.steering_limit])

    def input_bounds(self, direction: int = 1) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) applied input on a segment driven forward (+1) or in reverse (-1).

        Forward ``0 <= v <= speed_limit``, reverse ``-reverse_speed_limit <= v <= 0``.
        """
        if direction >= 0:
            return self.input_lower, self.input_upper
        return (np.array([-self.reverse_speed_limit, -self.steering_limit]),
                np.array([0.0, self.steering_limit]))

    @property
    def input_rate_limit(self) -> FloatArray:
        """Largest input change per second [m/s^2, rad/s]."""
        return np.array([self.acceleration_limit, self.steering_rate_limit])


def uses_actuated_model(values: Mapping[str, Any]) -> bool:
    """Whether the values ask for more than the kinematic model (lags, slip, disturbance)."""
    values = with_defaults(values)
    return (float(values["steering_time_constant"]) > 0.0
            or float(values["speed_time_constant"]) > 0.0
            or values["prediction_model"] != "kinematic"
            or float(values["disturbance_time_constant"]) > 0.0)


@dataclass(frozen=True)
class MpcResult:
    """One step's answer: the command, the plan behind it, and how it was obtained."""

    command: FloatArray  # [v (m/s), alpha (rad)] to apply now
    predicted_states: FloatArray  # (N+1, 3) predicted antenna states
    predicted_inputs: FloatArray  # (N, 2) planned applied inputs
    status: MpcStatus
    solver_status: str
    iterations: int
    solve_time_s: float  # OSQP's own time
    compute_time_s: float  # the whole step: linearise, update, solve, extract
    message: str = ""
    # (N, 2) applied inputs u = w + u_r of the QP solution as OSQP returned it, before any
    # clipping; None when no solution was used (fallback, stop). Limits are checked on these.
    raw_inputs: FloatArray | None = None


def _clip(values: FloatArray, lower: FloatArray, upper: FloatArray) -> FloatArray:
    """``np.clip`` (a new array) without its Python wrapper, which costs 1-2 us a call here."""
    clipped: FloatArray = np.maximum(values, lower)
    np.minimum(clipped, upper, out=clipped)
    return clipped


def _rate_terms(reference_inputs: FloatArray, previous: FloatArray, rate_weights: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """The reference's input steps d_k (N, 2) and the rate terms' linear part g (N, 2).

    Rate term k is ``(w_k - w_k-1 + d_k)' S_k (.)`` with ``d_0 = u_r,0 - previous``: it pulls
    w_k by S_k d_k and w_k-1 by -S_k d_k. ``rate_weights``: S (2,), or one per step (N, 2).
    """
    steps = np.empty_like(reference_inputs)
    steps[0] = reference_inputs[0] - previous
    steps[1:] = reference_inputs[1:] - reference_inputs[:-1]
    rate_pull = rate_weights * steps
    gradient = rate_pull.copy()
    gradient[:-1] -= rate_pull[1:]
    return steps, gradient


class LtvMpc:
    """The tracking controller: state and reference horizon in, command out."""

    def __init__(self, settings: MpcSettings) -> None:
        self.settings = settings
        n = settings.horizon_steps
        # The actuated model adds the wheels' actual steering angle (and speed) to the state.
        self._nx = STATE_SIZE if settings.actuated is None else settings.actuated.state_size
        self._state_count = self._nx * (n + 1)
        self._variable_count = self._state_count + INPUT_SIZE * n
        self._input_lower = settings.input_lower
        self._input_upper = settings.input_upper
        self._direction = 1  # forward bounds; see set_direction
        self._input_rate_limit = settings.input_rate_limit
        # Rate-limit half-widths of steps 1..N-1 (one step's worth); step 0's depends on the
        # time since the previous command.
        self._later_windows = np.tile(self._input_rate_limit * settings.step_time, (n - 1, 1))
        self._no_rate_window = np.full(INPUT_SIZE, INFINITY)
        self._build_constraints()
        self._build_cost()
        self._build_input_map()
        self._linear_cost = np.zeros(self._variable_count)
        # The settings OSQP is set up with (also for benchmarks that replay its QPs).
        self.solver_options: dict[str, Any] = {
            "verbose": False,
            "eps_abs": settings.solver_tolerance,
            "eps_rel": settings.solver_tolerance,
            "max_iter": settings.solver_max_iterations,
            "polishing": False,
            "warm_starting": True,
        }
        self._solver: QpSolver = OsqpSolver(self.current_qp(), self.solver_options)
        self._last_plan: FloatArray | None = None
        self._failures_in_a_row = 0
        self._actuated_reference = np.zeros((n + 1, self._nx))

    # -- QP structure, built once -------------------------------------------------------
    def _input_column(self, k: int) -> int:
        return self._state_count + INPUT_SIZE * k

    def _build_constraints(self) -> None:
        """Rows: initial error, dynamics (N blocks), input bounds (N), input rates (N)."""
        n = self.settings.horizon_steps
        rows: list[IntArray] = []
        cols: list[IntArray] = []
        values: list[FloatArray] = []

        def add(row: IntArray, col: IntArray, value: FloatArray) -> None:
            row, col, value = np.broadcast_arrays(row, col, value)
            rows.append(row.ravel())
            cols.append(col.ravel())
            values.append(value.ravel().astype(float))

        # Entries rewritten every step come first, in the order their arrays ravel:
        # A_k entries (0,2), (1,2) and all six entries of B_k.
        nx = self._nx
        k = np.arange(n)
        dyn_row = nx * (k + 1)
        # Varying A_k entries (row, column): the heading column, the steering column and the
        # speed column (in the order of ActuatedLinearization.state_entries).
        varying = ((0, 2), (1, 2), (0, 3), (1, 3), (2, 3), (0, 4), (1, 4), (2, 4))[
            : {STATE_SIZE: 2, ACTUATED_STATE_SIZE: 5, SPEED_STATE_SIZE: 8}[nx]]
        a_rows, a_cols = np.array(varying).T
        add(dyn_row[:, None] + a_rows, nx * k[:, None] + a_cols, np.ones((n, len(varying))))
        b_rows = dyn_row[:, None, None] + np.arange(STATE_SIZE)[None, :, None]
        b_cols = self._state_count + INPUT_SIZE * k[:, None, None] + np.arange(INPUT_SIZE)
        add(b_rows, b_cols, np.ones((n, STATE_SIZE, INPUT_SIZE)))
        self._dynamic_entry_count = sum(len(v) for v in values)
        self._varying_a_count = len(varying)
        # Constant entries: e_0 = measured error; A_k diagonal (1) and -e_{k+1}.
        diag = np.arange(self._state_count)
        add(diag[:nx], diag[:nx], np.ones(nx))
        block = (nx * k[:, None] + np.arange(nx)).ravel()
        diagonal = np.ones((n, nx))
        if nx >= ACTUATED_STATE_SIZE:
            # The servo: delta_k+1 = E delta_k + (1 - E) delta_c,k (E may be 0: kept stored).
            actuated = self.settings.actuated
            assert actuated is not None  # the actuator states come with the actuated model
            _, end_lag = actuated.step_lag(self.settings.step_time)
            diagonal[:, 3] = end_lag
            add(dyn_row + 3, self._state_count + INPUT_SIZE * k + 1,
                np.full(n, 1.0 - end_lag))
        if nx == SPEED_STATE_SIZE:  # the speed loop: v_k+1 = E_v v_k + (1 - E_v) v_c,k
            assert actuated is not None
            speed_end_lag = math.exp(-self.settings.step_time / actuated.speed_time_constant)
            diagonal[:, 4] = speed_end_lag
            add(dyn_row + 4, self._state_count + INPUT_SIZE * k, np.full(n, 1.0 - speed_end_lag))
        add(block + nx, block, diagonal.ravel())
        add(block + nx, block + nx, -np.ones(block.size))
        # Input bounds on w_k and rate rows w_k - w_{k-1} (w_0 alone: previous command).
        inputs = np.arange(INPUT_SIZE * n)
        bound_row0 = self._state_count
        rate_row0 = bound_row0 + INPUT_SIZE * n
        add(bound_row0 + inputs, self._state_count + inputs, np.ones(inputs.size))
        add(rate_row0 + inputs, self._state_count + inputs, np.ones(inputs.size))
        later = inputs[INPUT_SIZE:]
        add(rate_row0 + later, self._state_count + later - INPUT_SIZE, -np.ones(later.size))
        row_count = rate_row0 + INPUT_SIZE * n

        all_rows, all_cols = np.concatenate(rows), np.concatenate(cols)
        entry_ids = np.arange(1, all_rows.size + 1, dtype=float)
        pattern = sparse.coo_matrix(
            (entry_ids, (all_rows, all_cols)), shape=(row_count, self._variable_count)
        ).tocsc()
        # pattern.data[p] names the entry (in the order added) stored at CSC position p.
        csc_order = pattern.data.astype(np.int64) - 1
        pattern.data = np.concatenate(values)[csc_order]
        self._constraint_matrix = pattern
        # Where each rewritten entry sits in the CSC numbers OSQP is given.
        csc_position = np.empty_like(csc_order)
        csc_position[csc_order] = np.arange(csc_order.size)
        a_count = self._varying_a_count * n
        self._heading_column_positions = csc_position[:a_count]
        self._input_matrix_positions = csc_position[a_count : self._dynamic_entry_count]
        self._lower = np.zeros(row_count)
        self._upper = np.zeros(row_count)
        # Representative numbers for OSQP's scaling at setup.
        settings = self.settings
        sample_state = np.array([0.0, 0.0, math.pi / 4.0, settings.steering_limit / 2.0,
                                 settings.speed_limit / 2.0])[:nx]
        sample_input = np.array([settings.speed_limit / 2.0, settings.steering_limit / 2.0])
        _, heading_column, input_matrix = self._linearize(
            np.tile(sample_state, (n + 1, 1)), np.tile(sample_input, (n, 1))
        )
        self._write_dynamics(heading_column, input_matrix)

    def _build_cost(self) -> None:
        """Quadratic cost: stage and terminal error weights, input and input-rate weights.

        The input block's entries sit at known positions of P's CSC numbers, so a step can
        rewrite the rate weights (the lateral-jerk term grows them with speed) in place.
        """
        settings = self.settings
        n = settings.horizon_steps
        weights = np.zeros(self._nx)  # the actual steering angle and speed are not weighted
        weights[:STATE_SIZE] = settings.state_weights
        state_weights = np.tile(weights, n + 1)
        state_weights[-self._nx : len(state_weights) - self._nx + STATE_SIZE] = (
            settings.terminal_weights)
        rate = np.asarray(settings.input_rate_weights, dtype=float)
        self._rate_weights = rate
        self._input_weight_diagonal = np.tile(settings.input_weights, n).astype(float)
        self._step_rate_weights = np.tile(rate, (n, 1))
        diagonal, off_diagonal = self._input_block_numbers(self._step_rate_weights)
        # Upper triangle of P: the weighted states, then w_i with itself and with w_i+2.
        states = np.flatnonzero(state_weights)
        inputs = self._state_count + np.arange(INPUT_SIZE * n)
        rows = np.concatenate([states, inputs, inputs[:-INPUT_SIZE]])
        cols = np.concatenate([states, inputs, inputs[INPUT_SIZE:]])
        entry_ids = np.arange(1, rows.size + 1, dtype=float)
        pattern = sparse.coo_matrix((entry_ids, (rows, cols)),
                                    shape=(self._variable_count,) * 2).tocsc()
        csc_order = pattern.data.astype(np.int64) - 1
        csc_position = np.empty_like(csc_order)
        csc_position[csc_order] = np.arange(csc_order.size)
        self._input_diagonal_positions = csc_position[states.size : states.size + inputs.size]
        self._input_off_diagonal_positions = csc_position[states.size + inputs.size :]
        # OSQP minimises 1/2 z'Pz + q'z; the cost is z'Wz + 2 g'z, so P = 2W and q = 2g.
        pattern.data = 2.0 * np.concatenate([state_weights[states], diagonal, off_diagonal])[
            csc_order]
        self._cost_matrix = pattern

    def _input_block_numbers(self, step_rate_weights: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The input block of W for rate weights S_k (N, 2): its diagonal and (w_k, w_k+1) entries.

        Each w_k appears in the rate terms of steps k and k+1 (the last only in step N-1).
        """
        rates = step_rate_weights.ravel()
        diagonal = self._input_weight_diagonal + rates
        diagonal[:-INPUT_SIZE] += rates[INPUT_SIZE:]
        return diagonal, -rates[INPUT_SIZE:]

    def _lateral_jerk_rate_weights(self, reference_speeds: FloatArray,
                                   speed_bounds: FloatArray | None = None) -> FloatArray:
        """Rate weights S_k (N, 2) with the lateral-jerk term: the steering's grows with v_k^4.

        A steering step d_alpha in one step dt moves the lateral acceleration by about
        v^2 d_alpha / L, so weighting that jerk (``lateral_jerk_weight``, per (m/s^3)^2) adds
        ``weight v^4 / (L dt)^2`` to the steering's rate weight: steering at speed is damped,
        at walking pace it is not. ``v_k`` is the reference's speed of step k, in either
        direction, held to the speed bounds of the step (a limit of 3 m/s under a 12 m/s
        reference drives, and is damped, at 3). Each weight stops at the schema's top for
        ``input_rate_weights`` (:data:`~mpc_tracker.params.WEIGHT_LIMIT`), so OSQP's numbers
        stay bounded whatever the speed, wheelbase and step.
        """
        settings = self.settings
        weights = self._step_rate_weights
        scale = settings.lateral_jerk_weight / (settings.geometry.wheelbase
                                                * settings.step_time) ** 2
        speeds = np.abs(reference_speeds)
        if speed_bounds is not None:
            np.minimum(speeds, speed_bounds, out=speeds)
        weights[:, 1] = np.minimum(self._rate_weights[1] + scale * speeds ** 4,
                                   WEIGHT_LIMIT)
        return weights

    def input_numbers(
        self,
        step_data: FloatArray,
        later_windows: FloatArray,
        input_lower: FloatArray,
        input_upper: FloatArray,
    ) -> FloatArray:
        """The QP's numbers that depend on the inputs, written out; affine in ``step_data``.

        ``step_data`` is ``[u_r,0 .. u_r,N-1, applied input, first rate window]`` (2N + 4).
        Returns ``[l, u]`` of the input-bound rows, ``[l, u]`` of the rate rows and the input
        part of ``q``, in the order :meth:`solve` writes them: bounds on the applied input
        ``u = w + u_r``; rate rows on ``w_k - w_k-1 + d_k`` with the reference steps
        ``d_k = u_r,k - u_r,k-1`` (``u_r,-1`` the applied input); rate term k is
        ``(w_k - w_k-1 + d_k)' S (.)``, whose linear part pulls w_k by S d_k and w_k-1 by
        -S d_k. ``solve`` uses the map built from this (:meth:`_build_input_map`).
        """
        n = self.settings.horizon_steps
        reference_inputs = step_data[: INPUT_SIZE * n].reshape(n, INPUT_SIZE)
        previous = step_data[INPUT_SIZE * n : INPUT_SIZE * (n + 1)]
        windows = np.vstack((step_data[INPUT_SIZE * (n + 1) :], later_windows))
        steps, gradient = _rate_terms(reference_inputs, previous, self._rate_weights)
        return np.concatenate([
            (input_lower - reference_inputs).ravel(), (-windows - steps).ravel(),
            (input_upper - reference_inputs).ravel(), (windows - steps).ravel(),
            2.0 * gradient.ravel(),
        ])

    def _build_input_map(self) -> None:
        """:meth:`input_numbers` as ``map @ step_data + offsets``: one call a step, not twenty.

        The columns come from unit step data with the constants (limits, later windows) at
        zero, so they are exact (0, +-1, multiples of the rate weights); the offsets from
        zero step data with the constants. Dense while small, sparse beyond (cheaper there).
        """
        n = self.settings.horizon_steps
        size = INPUT_SIZE * (n + 2)
        no_constants = (np.zeros_like(self._later_windows), np.zeros(INPUT_SIZE),
                        np.zeros(INPUT_SIZE))
        columns = [self.input_numbers(unit, *no_constants) for unit in np.eye(size)]
        dense = np.column_stack(columns)
        self._input_map = dense if n <= 30 else sparse.csr_matrix(dense)
        self._input_offsets = self._constant_numbers()
        self._step_data = np.zeros(size)

    def _constant_numbers(self) -> FloatArray:
        """The offsets of the input map: :meth:`input_numbers` of the bounds and windows."""
        size = INPUT_SIZE * (self.settings.horizon_steps + 2)
        return self.input_numbers(np.zeros(size), self._later_windows, self._input_lower,
                                  self._input_upper)

    # -- per step ----------------------------------------------------------------------
    def _linearize(
        self, states: FloatArray, inputs: FloatArray, disturbance: FloatArray | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Model residual ``F(x_r,k, u_r,k) - x_r,k+1`` and the varying entries of ``A_k, B_k``.

        Those are ``A_k[:2, 2]`` (N, 2) and ``B_k`` (N, 3, 2); the rest of ``A_k`` is the
        identity in every model here. The residual keeps the prediction exact along a
        reference that is not itself a trajectory of the discrete model. The study's
        formulation has no such term.
        """
        settings = self.settings
        if settings.actuated is not None:
            lin = actuated_linearization(settings.actuated, states[:-1], inputs,
                                         settings.step_time, disturbance)
            return lin.next_states - states[1:], lin.state_entries, lin.input_matrix
        if settings.model == "study":
            a_matrix, b_matrix = study_linearization(states[:-1], inputs, settings.step_time)
            return np.zeros((len(inputs), STATE_SIZE)), a_matrix[:, :2, 2], b_matrix
        if settings.discretization == "rk4":
            next_states, heading_column, b_matrix = rk4_linearization_entries(
                states[:-1], inputs, settings.geometry, settings.step_time
            )
        else:
            next_states, a_matrix, b_matrix = euler_linearization(
                states[:-1], inputs, settings.geometry, settings.step_time
            )
            heading_column = a_matrix[:, :2, 2]
        return next_states - states[1:], heading_column, b_matrix

    def _write_dynamics(self, heading_column: FloatArray, input_matrix: FloatArray) -> None:
        """Write ``A_k[:2, 2]`` and ``B_k`` into the constraint matrix's CSC numbers, in place."""
        data = self._constraint_matrix.data
        data[self._heading_column_positions] = heading_column.ravel()
        data[self._input_matrix_positions] = input_matrix.ravel()

    def _write_rate_weights(self, step_rate_weights: FloatArray, reference_inputs: FloatArray,
                            previous: FloatArray, linear_cost: FloatArray) -> FloatArray:
        """Write rate weights S_k into P's numbers and the input part of q; returns P's numbers.

        The same terms as :meth:`input_numbers` (whose map holds the fixed weights): rate term
        k is ``(w_k - w_k-1 + d_k)' S_k (.)``.
        """
        diagonal, off_diagonal = self._input_block_numbers(step_rate_weights)
        data: FloatArray = self._cost_matrix.data
        data[self._input_diagonal_positions] = 2.0 * diagonal
        data[self._input_off_diagonal_positions] = 2.0 * off_diagonal
        _, gradient = _rate_terms(reference_inputs, previous, step_rate_weights)
        linear_cost[self._state_count :] = 2.0 * gradient.ravel()
        return data

    def current_qp(self) -> QuadraticProgram:
        """A copy of the QP last given to OSQP (before the first step: the one it was set up with).

        The benchmark replays these on a bare OSQP to time the solver on its own.
        """
        return QuadraticProgram(
            self._cost_matrix.copy(),
            self._linear_cost.copy(),
            self._constraint_matrix.copy(),
            self._lower.copy(),
            self._upper.copy(),
        )

    def set_direction(self, direction: int) -> None:
        """Bound the speed for driving forward (+1) or in reverse (-1) from the next solve.

        The input bounds enter the QP only through the offsets of the input map, so a change
        rewrites those (one call of :meth:`input_numbers`) and forgets the plan.
        """
        direction = 1 if direction >= 0 else -1
        if direction == self._direction:
            return
        self._direction = direction
        self._input_lower, self._input_upper = self.settings.input_bounds(direction)
        self._input_offsets = self._constant_numbers()
        self.reset()

    def _cap_speeds(self, speeds: FloatArray, bounds: FloatArray) -> None:
        """``|speeds| <= bounds`` in place, on the side the segment's direction drives."""
        if self._direction > 0:
            np.minimum(speeds, bounds, out=speeds)
        else:
            np.maximum(speeds, -bounds, out=speeds)

    def reset(self) -> None:
        """Forget the previous plan (e.g. after a new path or a long pause)."""
        self._last_plan = None
        self._failures_in_a_row = 0

    def solve(
        self,
        state: FloatArray,
        reference_states: FloatArray,
        reference_inputs: FloatArray,
        previous_command: FloatArray | None = None,
        elapsed_since_previous: float | None = None,
        disturbance: FloatArray | None = None,
        speed_bounds: FloatArray | None = None,
    ) -> MpcResult:
        """Command for ``state`` (3,) tracking ``reference_states`` (N+1, 3), inputs (N, 2).

        ``previous_command`` is the input applied now; the rate limits apply to the change
        from it over ``elapsed_since_previous`` seconds (default: one step). Never raises:
        bad numbers or a failed solve give a fallback result with a status and message.
        With the actuated model the state is (4,), the wheels' actual steering last (and (5,),
        the actual speed last, with a speed loop), the
        reference is made consistent with slip and ``disturbance`` (2,) [d_y, d_w] (or (N, 2),
        one per step), and the disturbance enters the prediction. ``speed_bounds`` (N,)
        (m/s), a speed limit of the stack, bound each planned speed below ``speed_limit``;
        None: ``speed_limit`` alone.
        """
        started = time.perf_counter()
        settings = self.settings
        n = settings.horizon_steps
        state = np.asarray(state, dtype=float)
        reference_states = np.asarray(reference_states, dtype=float)
        reference_inputs = np.asarray(reference_inputs, dtype=float)
        problem = self._check_inputs(state, reference_states, reference_inputs, previous_command)
        problem = problem or self._check_elapsed(elapsed_since_previous)
        if problem:
            return self._stop(previous_command, MpcStatus.INVALID_INPUT, problem, started)

        ref_states = reference_states
        headings = ref_states[:, 2]
        if np.abs(headings[1:] - headings[:-1]).max() >= math.pi:  # else unwrap is a no-op
            ref_states = reference_states.copy()
            ref_states[:, 2] = np.unwrap(headings)
        actuated = settings.actuated
        if actuated is not None:
            ref_states, reference_inputs = adapt_reference(actuated, ref_states,
                                                           reference_inputs, disturbance)
            # The wheels at the reference's steering (the last held); a buffer of this
            # controller's, read only within the step (the prediction below is a new array).
            full_states = self._actuated_reference
            full_states[:, :STATE_SIZE] = ref_states
            full_states[:-1, STATE_SIZE] = reference_inputs[:, 1]
            full_states[-1, STATE_SIZE] = reference_inputs[-1, 1]
            if actuated.has_speed_state:  # and the speed at the reference's
                full_states[:-1, STATE_SIZE + 1] = reference_inputs[:, 0]
                full_states[-1, STATE_SIZE + 1] = reference_inputs[-1, 0]
            ref_states = full_states
        lower_input, upper_input = self._input_lower, self._input_upper
        if previous_command is None:
            previous = _clip(reference_inputs[0], lower_input, upper_input)
            first_window = self._no_rate_window
        else:
            previous = _clip(previous_command, lower_input, upper_input)
            elapsed = (
                settings.step_time if elapsed_since_previous is None else elapsed_since_previous
            )
            first_window = self._input_rate_limit * max(elapsed, 1e-3)

        residual, heading_column, input_matrix = self._linearize(ref_states, reference_inputs,
                                                                 disturbance)
        self._write_dynamics(heading_column, input_matrix)
        lower, upper = self._lower, self._upper
        initial_error = state - ref_states[0]
        initial_error[2] = wrap_angle(initial_error[2])
        nx = self._nx
        lower[:nx] = upper[:nx] = initial_error
        lower[nx : self._state_count] = upper[nx : self._state_count] = (
            -residual.ravel()
        )
        # Input bounds, rate rows and the input part of q (see input_numbers); the state
        # part of the linear cost stays zero.
        step_data, inputs = self._step_data, INPUT_SIZE * n
        step_data[:inputs] = reference_inputs.ravel()
        step_data[inputs : inputs + INPUT_SIZE] = previous
        step_data[inputs + INPUT_SIZE :] = first_window
        numbers = self._input_map @ step_data
        numbers += self._input_offsets
        lower[self._state_count :] = numbers[: 2 * inputs]
        upper[self._state_count :] = numbers[2 * inputs : 4 * inputs]
        linear_cost = self._linear_cost
        linear_cost[self._state_count :] = numbers[4 * inputs :]
        cost_values = None
        if settings.lateral_jerk_weight > 0.0:
            cost_values = self._write_rate_weights(
                self._lateral_jerk_rate_weights(reference_inputs[:, 0], speed_bounds),
                reference_inputs, previous, linear_cost)
        if speed_bounds is not None:  # |v_k| <= bound_k: the rows' upper ends forward,
            # v_k - v_r,k <= bound_k - v_r,k; their lower ends in reverse
            rows = slice(self._state_count, self._state_count + inputs, INPUT_SIZE)
            if self._direction > 0:
                np.minimum(upper[rows], speed_bounds - reference_inputs[:, 0], out=upper[rows])
            else:
                np.maximum(lower[rows], -speed_bounds - reference_inputs[:, 0], out=lower[rows])

        answer = self._solver.solve(linear_cost, lower, upper, self._constraint_matrix.data,
                                    cost_values)
        status_text, solution = answer.status, answer.solution
        status = _ACCEPTED_STATUS.get(status_text)
        if status is None or solution is None or not math.isfinite(np.add.reduce(solution)):
            return self._fallback(previous, first_window, status_text, answer, started,
                                  speed_bounds)

        errors = solution[: self._state_count].reshape(n + 1, nx)
        deviations = solution[self._state_count :].reshape(n, INPUT_SIZE)
        raw_inputs = reference_inputs + deviations
        plan = _clip(raw_inputs, lower_input, upper_input)
        if speed_bounds is not None:
            self._cap_speeds(plan[:, 0], speed_bounds)
        if previous_command is not None:
            plan[0] = _clip(plan[0], previous - first_window, previous + first_window)
        self._last_plan = plan
        self._failures_in_a_row = 0
        predicted = ref_states + errors  # headings continuous along the reference's branch
        if nx != STATE_SIZE:
            predicted = predicted[:, :STATE_SIZE]
        return MpcResult(
            command=plan[0].copy(),
            predicted_states=predicted,
            predicted_inputs=plan,
            status=status,
            solver_status=status_text,
            iterations=answer.iterations,
            solve_time_s=answer.solve_time_s,
            compute_time_s=time.perf_counter() - started,
            raw_inputs=raw_inputs,
        )

    def _check_inputs(
        self,
        state: FloatArray,
        reference_states: FloatArray,
        reference_inputs: FloatArray,
        previous_command: FloatArray | None,
    ) -> str:
        n = self.settings.horizon_steps
        shapes_fit = (
            state.shape == (self._nx,)
            and reference_states.shape == (n + 1, STATE_SIZE)
            and reference_inputs.shape == (n, INPUT_SIZE)
            and (previous_command is None or np.shape(previous_command) == (INPUT_SIZE,))
        )
        if shapes_fit:
            # A sum is finite only if every term is: one check for all the numbers. (Huge
            # finite numbers that overflow it go on to the checks below, which pass them.)
            add = np.add.reduce  # ndarray.sum without its Python wrapper
            total = float(add(state) + add(reference_states, None) + add(reference_inputs, None))
            if previous_command is not None:
                total += float(previous_command[0]) + float(previous_command[1])
            if math.isfinite(total):
                return ""
        if state.shape != (self._nx,) or not np.isfinite(state).all():
            return f"state must be {self._nx} finite numbers, got {state!r}"
        if reference_states.shape != (n + 1, STATE_SIZE):
            return f"reference states must have shape ({n + 1}, 3), got {reference_states.shape}"
        if reference_inputs.shape != (n, INPUT_SIZE):
            return f"reference inputs must have shape ({n}, 2), got {reference_inputs.shape}"
        if not (np.isfinite(reference_states).all() and np.isfinite(reference_inputs).all()):
            return "reference contains NaN or Inf"
        if previous_command is not None and (
            np.shape(previous_command) != (INPUT_SIZE,)
            or not np.isfinite(previous_command).all()
        ):
            return f"previous command must be 2 finite numbers, got {previous_command!r}"
        return ""

    @staticmethod
    def _check_elapsed(elapsed: float | None) -> str:
        if elapsed is None or (math.isfinite(elapsed) and elapsed >= 0.0):
            return ""
        return f"time since the previous command must be finite and >= 0 s, got {elapsed!r}"

    def _fallback(
        self,
        previous: FloatArray,
        first_window: FloatArray,
        solver_status: str,
        answer: QpAnswer,
        started: float,
        speed_bounds: FloatArray | None = None,
    ) -> MpcResult:
        """Previous plan shifted by one step per failure (within the rate limits), else a stop.

        The shifted speeds stay within ``speed_bounds`` (N,), a limit that came since the plan.
        """
        self._failures_in_a_row += 1
        message = f"OSQP returned '{solver_status}'"
        plan = self._last_plan
        if plan is None or self._failures_in_a_row >= len(plan):
            return self._stop(previous, MpcStatus.FALLBACK_STOP, message, started, solver_status)
        shifted = np.vstack((plan[self._failures_in_a_row :],
                             np.repeat(plan[-1:], self._failures_in_a_row, axis=0)))
        if speed_bounds is not None:
            self._cap_speeds(shifted[:, 0], speed_bounds)
        shifted[0] = np.clip(shifted[0], previous - first_window, previous + first_window)
        return MpcResult(
            command=shifted[0].copy(),
            predicted_states=np.full((len(plan) + 1, STATE_SIZE), np.nan),
            predicted_inputs=shifted,
            status=MpcStatus.FALLBACK_SHIFTED,
            solver_status=solver_status,
            iterations=answer.iterations,
            solve_time_s=answer.solve_time_s,
            compute_time_s=time.perf_counter() - started,
            message=message + f"; using the previous plan shifted by {self._failures_in_a_row}",
        )

    def _stop(
        self,
        previous_command: FloatArray | None,
        status: MpcStatus,
        message: str,
        started: float,
        solver_status: str = "not run",
    ) -> MpcResult:
        """Zero speed, steering held where it is (no jump of the wheels)."""
        settings = self.settings
        steering = 0.0
        if (
            previous_command is not None
            and np.shape(previous_command) == (INPUT_SIZE,)
            and np.isfinite(previous_command[1])
        ):
            steering = float(np.clip(previous_command[1], -settings.steering_limit,
                                     settings.steering_limit))
        command = np.array([0.0, steering])
        n = settings.horizon_steps
        self._last_plan = None
        return MpcResult(
            command=command,
            predicted_states=np.full((n + 1, STATE_SIZE), np.nan),
            predicted_inputs=np.tile(command, (n, 1)),
            status=status,
            solver_status=solver_status,
            iterations=0,
            solve_time_s=0.0,
            compute_time_s=time.perf_counter() - started,
            message=message,
        )
