# SPDX-License-Identifier: Apache-2.0
"""The antenna model with what the vehicle adds: a steering servo, tyre slip, a disturbance.

State ``[x, y, phi, delta]``, or ``[x, y, phi, delta, v]`` with a speed loop: antenna
position (m), heading (rad), the wheels' actual steering angle (rad) and the rear axle's actual
speed (m/s); input ``[v_c, delta_c]``: commanded rear-axle speed (m/s) and steering (rad).

- Steering servo: ``delta`` follows ``delta_c`` as a first-order lag of time constant
  ``tau`` (0: at once, the kinematic model of :mod:`model`). Within a step the lag is solved
  exactly, so each RK4 stage sees the steering of its own time.
- Speed loop (``speed_time_constant`` > 0): the rear axle's speed ``v`` follows ``v_c`` as a
  first-order lag too (engine, brakes and the drive's own controller take 0.2-0.6 s on a
  car), solved exactly within the step in the same way; the speed is then a state.
- Tyre slip (``prediction_model: dynamic``): the linear-tyre single track with its lateral
  and yaw modes settled. Those modes take m v / (C_f + C_r), a few hundredths of a second on
  a car, well inside a 0.1 s step (and stiff for RK4 at that step at low speed), so the
  steady-state solution is what a step sees: yaw rate ``w = v delta / (L + K v |v|)`` with the
  understeer gradient ``K = (m / L)(l_r / C_f - l_f / C_r)`` and the rear axle sliding
  outwards at ``-c v |v| w``, ``c = m l_f / (C_r L)``. A tyre's force opposes its sliding,
  ``F = -C u / |v|`` (u its lateral velocity), so ``v |v|``, not ``v^2``: reversing, the
  same circle needs the rear axle to slide outwards too, and a car that understeers forwards
  oversteers backwards (``L - K v^2``). The textbook ``alpha = -u / v`` (CommonRoad's ST
  model) pushes the tyres along their sliding when v < 0 and diverges. The lag the settling
  adds looks like a steering lag and is left to ``tau``.
- Disturbance ``d = [d_y, d_w]``: a slow lateral velocity of the antenna (m/s, body frame)
  and a yaw-rate offset (rad/s) that the estimator learns (offset-free tracking).

The antenna velocity is ``(v + w k(v) + i d_y) e^(i phi)`` with ``k(v) = -b + i (a - c v |v|)``
and the heading rate ``w + d_w``: the complex form of :mod:`model` with stage-wise yaw rates.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from mpc_tracker.control.arrays import ComplexArray, FloatArray
from mpc_tracker.control.model import (
    RK4_STAGE_OFFSETS,
    RK4_STAGE_WEIGHTS,
    FloatOrArray,
    VehicleGeometry,
)

ACTUATED_STATE_SIZE = 4  # pose and the wheels' angle; a speed loop adds the speed
SPEED_STATE_SIZE = 5
GRAVITY = 9.81  # m/s^2
# Stage i's heading moves by H_i times stage i-1's heading rate (RK4: 0, dt/2, dt/2, dt).
_HEADING_STEP = RK4_STAGE_OFFSETS
_PREVIOUS_STAGE = np.array([0, 0, 1, 2])
_NO_DISTURBANCE = np.zeros(2)


@dataclass(frozen=True)
class ActuatedModel:
    """Servo lag, slip coefficients and geometry of the prediction model."""

    geometry: VehicleGeometry = VehicleGeometry()
    steering_time_constant: float = 0.0  # s
    understeer_gradient: float = 0.0  # K (s^2/m): w = v delta / (L + K v |v|)
    rear_slip_coefficient: float = 0.0  # c (s^2/m): rear axle slides at -c v |v| w
    linear_steering: bool = False  # linear tyres: delta; kinematic: tan(delta)
    steering_rate_limit: float = math.inf  # rad/s of the servo (estimator only)
    speed_time_constant: float = 0.0  # s of the speed loop (0: the speed follows at once)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> ActuatedModel:
        """The model the schema values name (``prediction_model``, ``steering_time_constant``)."""
        geometry = VehicleGeometry.from_parameters(values)
        understeer = slip = 0.0
        dynamic = values["prediction_model"] == "dynamic"
        if dynamic:
            understeer, slip = slip_coefficients(
                geometry.wheelbase, float(values["vehicle_mass"]),
                float(values["cog_to_rear_axle"]), float(values["cornering_stiffness_front"]),
                float(values["cornering_stiffness_rear"]))
        return cls(geometry, float(values["steering_time_constant"]), understeer,
                   slip, dynamic, float(values["steering_rate_limit"]),
                   float(values["speed_time_constant"]))

    @property
    def has_speed_state(self) -> bool:
        """Whether the actual speed is a state (a speed loop with a lag)."""
        return self.speed_time_constant > 0.0

    @property
    def state_size(self) -> int:
        """4 (pose, wheels' angle), or 5 with the speed loop's actual speed."""
        return SPEED_STATE_SIZE if self.has_speed_state else ACTUATED_STATE_SIZE

    def step_lag(self, step_time: float) -> tuple[FloatArray, float]:
        """(share of ``delta - delta_c`` left at the four stage times, and at the step's end)."""
        tau = self.steering_time_constant
        if tau <= 0.0:
            return np.zeros(4), 0.0
        return np.exp(-RK4_STAGE_OFFSETS * step_time / tau), math.exp(-step_time / tau)

    def yaw_rate(self, speed: FloatOrArray, steering: FloatOrArray) -> FloatOrArray:
        """``w(v, delta)`` (rad/s) without the disturbance; floats or arrays alike."""
        shape = steering if self.linear_steering else np.tan(steering)
        rate: FloatOrArray = speed * shape / (self.geometry.wheelbase
                                              + self.understeer_gradient * speed * np.abs(speed))
        return rate

    def steering_for(self, speed: FloatArray, yaw_rate: FloatArray) -> FloatArray:
        """The steering angle whose yaw rate at ``speed`` is ``yaw_rate`` (inverse of yaw_rate)."""
        speed = np.asarray(speed, dtype=float)
        safe = np.where(np.abs(speed) > 1e-6, speed, 1e-6)
        length = (self.geometry.wheelbase + self.understeer_gradient * (speed * np.abs(speed))
                  if self.understeer_gradient else self.geometry.wheelbase)
        shape = yaw_rate * length / safe
        return shape if self.linear_steering else np.arctan(shape)


def slip_coefficients(wheelbase: float, mass: float, cog_to_rear: float,
                      stiffness_front: float, stiffness_rear: float) -> tuple[float, float]:
    """(understeer gradient K, rear slip coefficient c) of a linear-tyre single track (s^2/m)."""
    cog_to_front = wheelbase - cog_to_rear
    understeer = mass / wheelbase * (cog_to_rear / stiffness_front
                                     - cog_to_front / stiffness_rear)
    return understeer, mass * cog_to_front / (stiffness_rear * wheelbase)


class _Stages:
    """One step's four RK4 stages with the steering of each stage (..., 4) given.

    Few numpy calls on the horizon's arrays (the MPC's hot path): terms that vanish for the
    model at hand (no understeer, no slip, no disturbance) are not computed.
    """

    def __init__(self, model: ActuatedModel, state: FloatArray, speed_column: FloatArray,
                 stage_steering: FloatArray, step_time: float, disturbance: FloatArray
                 ) -> None:
        """``speed_column``: (..., 1) a speed held over the step, or (..., 4) each stage's."""
        geometry = model.geometry
        # v |v|, which is v^2 driving forward: see the module docstring on reversing.
        self.speed_squared = speed_column * np.abs(speed_column)
        # w_i = v shape(delta_i) / (L + K v^2), shape = delta (linear tyres) or tan(delta).
        self.shape = stage_steering if model.linear_steering else np.tan(stage_steering)
        self.denominator = (geometry.wheelbase + model.understeer_gradient * self.speed_squared
                            if model.understeer_gradient else geometry.wheelbase)
        self.yaw_per_shape = speed_column / self.denominator  # (..., 1) or (..., 4)
        self.yaw = self.yaw_per_shape * self.shape  # (..., 4)
        lateral, yaw_offset = _disturbance_terms(disturbance, columns=True)
        self.rates = self.yaw if yaw_offset is None else self.yaw + yaw_offset
        # Stage headings: phi_i = phi + H_i dt w_{i-1} (w_{-1} unused).
        self.weights, heading_steps, self.next_turns = _stage_constants(step_time)
        headings = heading_steps * self.rates[..., _PREVIOUS_STAGE]
        headings += state[..., 2:3]
        slip = model.rear_slip_coefficient
        self.offset: complex | ComplexArray = complex(-geometry.gps_offset_left,
                                                      geometry.gps_offset_forward)
        if slip:
            self.offset = self.offset - np.complex128(1j * slip) * self.speed_squared
        gains = self.yaw * self.offset
        gains += speed_column
        if lateral is not None:
            gains += 1j * lateral
        # e^(i phi_i) and the antenna velocity g_i e^(i phi_i) of each stage, RK4-weighted.
        self.weighted_units: ComplexArray = np.exp(1j * headings)
        self.weighted_units *= self.weights
        self.weighted_moves: ComplexArray = gains * self.weighted_units
        self.displacement = _sum_stages(self.weighted_moves)
        self.turn = self.rates @ self.weights


class ActuatedLinearization(NamedTuple):
    """The step map around ``(x, u)`` and the Jacobian entries that vary.

    ``A`` is the identity with ``A[:2, 2]``, ``A[:3, 3]`` varying and ``A[3, 3] = E``;
    ``B[:3]`` varies and ``B[3] = (0, 1 - E)``, with ``E`` the lag left after a step. With a
    speed loop also ``A[:3, 4]`` varies, ``A[4, 4] = E_v`` and ``B[4] = (1 - E_v, 0)``.
    """

    next_states: FloatArray  # (..., 4 or 5)
    # (..., 5): A[0, 2], A[1, 2], A[0, 3], A[1, 3], A[2, 3]; (..., 8) with A[0:3, 4] after
    state_entries: FloatArray
    input_matrix: FloatArray  # (..., 3, 2): B[:3]


def stage_step(model: ActuatedModel, state: FloatArray, speed: float | FloatArray,
               stage_steering: FloatArray, step_time: float,
               disturbance: FloatArray | None = None) -> FloatArray:
    """Antenna pose (3,) one step on, the steering (and speed, or one speed) of the stages (4,)."""
    d = _NO_DISTURBANCE if disturbance is None else np.asarray(disturbance, dtype=float)
    state = np.asarray(state, dtype=float)
    stages = _Stages(model, state, np.atleast_1d(np.asarray(speed, dtype=float)),
                     np.asarray(stage_steering), step_time, d)
    return np.array([state[0] + stages.displacement.real, state[1] + stages.displacement.imag,
                     state[2] + stages.turn])


def actuated_step(model: ActuatedModel, state: FloatArray, control: FloatArray,
                  step_time: float, disturbance: FloatArray | None = None) -> FloatArray:
    """The state (..., 4 or 5) one step on with the input (..., 2) held (lags, no rate limit)."""
    return actuated_linearization(model, state, control, step_time, disturbance).next_states


def actuated_linearization(model: ActuatedModel, state: FloatArray, control: FloatArray,
                           step_time: float, disturbance: FloatArray | None = None
                           ) -> ActuatedLinearization:
    """Next state and the exact Jacobian entries of the step map (chain rule through stages).

    Speed, actual and commanded steering move the step through the stage yaw rates ``w_i``
    (the speed also through the gains ``g_i``; with a speed loop, the stage speeds are shares
    of the actual and the commanded speed, as the steering is): a change ``dw_i`` swings the offset,
    ``k dw_i dt/6 m_i e^(i phi_i)``, and turns the next stage's heading by ``H_i+1 dt dw_i``,
    ``i H_i+1 dt dt/6 m_i+1 g_i+1 e^(i phi_i+1)``. With these per-stage responses (x, y; and
    ``dt/6 m_i`` for phi), the three inputs' Jacobian entries are matrix products of their
    stage yaw-rate changes (..., 3, 4): a few numpy calls for the whole horizon.
    """
    state, control = np.asarray(state, dtype=float), np.asarray(control, dtype=float)
    d = _NO_DISTURBANCE if disturbance is None else np.asarray(disturbance, dtype=float)
    speed, command = control[..., 0], control[..., 1]
    lags, shares, end_lag = _lag_shares(model.steering_time_constant, step_time)
    gap = state[..., 3] - command
    stage_steering = gap[..., None] * lags
    stage_steering += command[..., None]
    speed_state = model.has_speed_state
    if speed_state:  # stage speeds: the lag from the actual toward the commanded speed
        speed_lags, speed_shares, speed_end_lag = _lag_shares(model.speed_time_constant,
                                                                step_time)
        speed_gap = state[..., 4] - speed
        speed_column = speed_gap[..., None] * speed_lags
        speed_column += speed[..., None]
    else:
        speed_column = speed[..., None]
    stages = _Stages(model, state, speed_column, stage_steering, step_time, d)
    batch = speed.shape
    # Stage yaw-rate changes per unit commanded speed, actual and commanded steering (and
    # actual speed).
    yaw_changes = np.empty(batch + (4 if speed_state else 3, 4))
    wheelbase, understeer = model.geometry.wheelbase, model.understeer_gradient
    if understeer:
        per_speed: FloatArray | float = ((wheelbase - understeer * stages.speed_squared)
                     / (stages.denominator * stages.denominator))
    else:
        per_speed = 1.0 / wheelbase
    np.multiply(stages.shape, per_speed, out=yaw_changes[..., 0, :])
    if speed_state:
        np.multiply(yaw_changes[..., 0, :], speed_lags, out=yaw_changes[..., 3, :])
        yaw_changes[..., 0, :] *= speed_shares[1]
    by_steering = (stages.yaw_per_shape if model.linear_steering
                   else stages.yaw_per_shape * (1.0 + stages.shape * stages.shape))
    np.multiply(by_steering[..., None, :], shares, out=yaw_changes[..., 1:3, :])
    # Per-stage responses of (x + i y) to dw_i: the offset swing and the next stage's turn.
    swing = stages.offset * stages.weighted_units
    swing[..., :3] += stages.next_turns * stages.weighted_moves[..., 1:]
    moved = yaw_changes @ _xy(swing)  # (..., 3 inputs, x and y)
    turned = yaw_changes @ stages.weights  # (..., 3 inputs)
    # The speed also moves the gains directly: d g_i / dv = 1 + w_i dk/dv, dk/dv = -2 i c |v|.
    direct: ComplexArray = stages.weighted_units
    if model.rear_slip_coefficient:
        direct = direct - ((2j * model.rear_slip_coefficient) * np.abs(speed_column)
                           * stages.yaw * stages.weighted_units)
    if speed_state:
        moved[..., 0, :] += _xy(direct @ speed_shares[1])
        moved[..., 3, :] += _xy(direct @ speed_lags)
    else:
        moved[..., 0, :] += _xy(_sum_stages(direct))

    displacement = _xy(stages.displacement)
    next_states = np.empty(batch + (model.state_size,))
    next_states[..., :2] = displacement
    next_states[..., 2] = stages.turn
    next_states[..., :3] += state[..., :3]
    next_states[..., 3] = command + gap * end_lag
    entries = np.empty(batch + (8 if speed_state else 5,))
    entries[..., :2] = displacement[..., ::-1]
    entries[..., 0] *= -1.0  # d(x + i y)/d phi = i D
    entries[..., 2:4] = moved[..., 1, :]
    entries[..., 4] = turned[..., 1]
    if speed_state:
        next_states[..., 4] = speed + speed_gap * speed_end_lag
        entries[..., 5:7] = moved[..., 3, :]
        entries[..., 7] = turned[..., 3]
    input_matrix = np.empty(batch + (3, 2))
    input_matrix[..., :2, :] = np.swapaxes(moved[..., ::2, :], -1, -2)
    input_matrix[..., 2, :] = turned[..., ::2]
    return ActuatedLinearization(next_states, entries, input_matrix)


@functools.lru_cache(maxsize=16)
def _stage_constants(step_time: float) -> tuple[FloatArray, FloatArray, ComplexArray]:
    """RK4 weights ``dt/6 m_i``, heading steps ``H_i dt`` and ``i H_i+1 dt`` (read-only)."""
    weights = (step_time / 6.0) * RK4_STAGE_WEIGHTS
    heading_steps = step_time * _HEADING_STEP
    next_turns = np.complex128(1j) * heading_steps[1:]
    for constant in (weights, heading_steps, next_turns):
        constant.flags.writeable = False
    return weights, heading_steps, next_turns


def _disturbance_terms(disturbance: FloatArray, columns: bool = False) -> tuple[Any, Any]:
    """(d_y, d_w) of a disturbance, each None where it is zero.

    A disturbance (2,) holds over the horizon: two numbers. One of (N, 2) gives each step
    its own (the MPC's horizon on a reverse segment,
    :meth:`~mpc_tracker.control.estimator.StateEstimator.disturbance_along`): (N,) each, or
    ``columns`` (N, 1) against the step's four stages.
    """
    if disturbance.ndim == 1:
        return (disturbance[0] or None), (disturbance[1] or None)
    per_step = disturbance[:, :, None] if columns else disturbance
    lateral, yaw = per_step[:, 0], per_step[:, 1]
    return (lateral if lateral.any() else None), (yaw if yaw.any() else None)


def _sum_stages(values: ComplexArray) -> ComplexArray | np.complex128:
    """Sum over the last (stage) axis, without ndarray.sum's Python wrapper; a number for (4,)."""
    total: ComplexArray | np.complex128 = np.add.reduce(values, axis=-1)
    return total


def _xy(values: ComplexArray | np.complex128) -> FloatArray:
    """Complex numbers (...) as (..., 2) real and imaginary parts, a view (no copy)."""
    return np.asarray(values)[..., None].view(np.float64)


@functools.lru_cache(maxsize=16)
def _lag_shares(time_constant: float, step_time: float
                  ) -> tuple[FloatArray, FloatArray, float]:
    """A first-order lag's shares (:meth:`ActuatedModel.step_lag`), once per constant and step.

    The servo's and the speed loop's, read-only. Also (2, 4): each stage value's share of the
    actual and of the commanded value.
    """
    lags, end_lag = ActuatedModel(steering_time_constant=time_constant).step_lag(step_time)
    shares = np.stack((lags, 1.0 - lags))
    lags.flags.writeable = shares.flags.writeable = False
    return lags, shares, end_lag


def actuated_matrices(model: ActuatedModel, state: FloatArray, control: FloatArray,
                      step_time: float, disturbance: FloatArray | None = None
                      ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Next state and the full ``(A, B)`` (..., n, n), (..., n, 2) of the step map (n = 4, 5)."""
    lin = actuated_linearization(model, state, control, step_time, disturbance)
    _, end_lag = model.step_lag(step_time)
    shape, size = lin.next_states.shape[:-1], model.state_size
    a_matrix = np.zeros(shape + (size, size))
    a_matrix[..., :, :] = np.eye(size)
    a_matrix[..., 3, 3] = end_lag
    a_matrix[..., 0, 2], a_matrix[..., 1, 2] = lin.state_entries[..., 0], lin.state_entries[..., 1]
    a_matrix[..., :3, 3] = lin.state_entries[..., 2:5]
    b_matrix = np.zeros(shape + (size, 2))
    b_matrix[..., :3, :] = lin.input_matrix
    b_matrix[..., 3, 1] = 1.0 - end_lag
    if model.has_speed_state:
        speed_end_lag = math.exp(-step_time / model.speed_time_constant)
        a_matrix[..., 4, 4] = speed_end_lag
        a_matrix[..., :3, 4] = lin.state_entries[..., 5:]
        b_matrix[..., 4, 0] = 1.0 - speed_end_lag
    return lin.next_states, a_matrix, b_matrix


def servo_pieces(model: ActuatedModel, steering: float, command: float, span: float
                 ) -> list[tuple[float, FloatArray, float]]:
    """The rate-limited servo over ``span`` s: (duration, stage steering (4,), end) pieces.

    The servo turns at its rate limit while the lag would ask for more (a ramp), then follows
    the lag; each piece is one regime, so RK4 stages see the exact steering.
    """
    tau, rate = model.steering_time_constant, model.steering_rate_limit
    gap = command - steering
    pieces: list[tuple[float, FloatArray, float]] = []
    ramp_time = 0.0
    if math.isfinite(rate) and rate > 0.0 and abs(gap) > rate * tau:
        ramp_time = min((abs(gap) - rate * tau) / rate, span)
    if ramp_time > 1e-12:
        turn = math.copysign(rate, gap)
        end = steering + turn * ramp_time
        pieces.append((ramp_time, steering + turn * ramp_time * RK4_STAGE_OFFSETS, end))
        steering = end
    rest = span - ramp_time
    if rest > 1e-12:
        lags, end_lag = model.step_lag(rest)
        pieces.append((rest, command + (steering - command) * lags,
                       command + (steering - command) * end_lag))
    return pieces


def speed_piece(model: ActuatedModel, speed: float, command: float, span: float
                ) -> tuple[FloatArray, float]:
    """The speed loop over ``span`` s: (stage speeds (4,), end speed), the exact lag."""
    if not model.has_speed_state:
        return np.full(4, command), command
    lags = np.exp(-RK4_STAGE_OFFSETS * span / model.speed_time_constant)  # the last: the end's
    return command + (speed - command) * lags, command + (speed - command) * float(lags[3])


def adapt_reference(model: ActuatedModel, states: FloatArray, inputs: FloatArray,
                    disturbance: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Reference heading and steering consistent with slip and disturbance, same path.

    The reference comes from the kinematic model: its yaw rate ``w_r = v tan(delta_r) / L``
    and the direction of its antenna velocity are the path's. The model here needs the
    steering that gives ``w_r`` (with ``d_w``) and the heading that points its antenna
    velocity along the path; otherwise the cost pulls the heading against the position.
    Without slip, understeer and disturbance that is the reference as given (returned as is).
    ``disturbance`` (2,) holds over the horizon; (N, 2) is one per step.
    """
    d = _NO_DISTURBANCE if disturbance is None else np.asarray(disturbance, dtype=float)
    d_y, d_w = _disturbance_terms(d)
    slip = model.rear_slip_coefficient
    if not (slip or model.understeer_gradient or model.linear_steering or d_y is not None
            or d_w is not None):
        return states, inputs  # arctan(tan(delta_r)) and no heading shift: the kinematic model
    geometry = model.geometry
    speed = inputs[:, 0]
    path_yaw = speed * np.tan(inputs[:, 1]) / geometry.wheelbase
    steering = model.steering_for(speed, path_yaw if d_w is None else path_yaw - d_w)
    moving = np.abs(speed) > 1e-3  # either way: reversing is moving (speed > 0 was not)
    everywhere = moving.all()
    adapted_inputs = inputs.copy()
    adapted_inputs[:, 1] = steering if everywhere else np.where(moving, steering, inputs[:, 1])
    if not (slip or d_y is not None):  # the antenna velocity's direction is the kinematic model's
        return states, adapted_inputs
    a, b = geometry.gps_offset_forward, geometry.gps_offset_left
    along = speed - b * path_yaw if b else speed
    lateral = (a - slip * (speed * np.abs(speed))) * path_yaw if slip else a * path_yaw
    if d_y is not None:
        lateral = lateral + d_y
    shift = np.arctan2(a * path_yaw, along)
    shift -= np.arctan2(lateral, along)
    if np.any(along < 0.0):  # reversing: both directions near +-pi, their difference wrapped
        shift = (shift + np.pi) % (2.0 * np.pi) - np.pi
    if not everywhere:
        shift = np.where(moving, shift, 0.0)
    adapted_states = states.copy()
    adapted_states[:-1, 2] += shift
    adapted_states[-1, 2] += shift[-1]
    return adapted_states, adapted_inputs
