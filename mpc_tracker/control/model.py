# SPDX-License-Identifier: Apache-2.0
"""Kinematics of a car-like robot seen from its GPS antenna, and their discretisations.

State ``x = [x, y, phi]``: antenna position (m, ENU) and heading (rad).
Input ``u = [v, alpha]``: rear-axle speed (m/s) and front steering angle (rad).
All functions broadcast over leading axes, so a whole horizon is linearised in one call:
states ``(..., 3)`` and inputs ``(..., 2)`` give Jacobians ``(..., 3, 3)`` and ``(..., 3, 2)``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, TypeVar, overload

import numpy as np

from mpc_tracker.control.arrays import FloatArray

STATE_SIZE = 3
INPUT_SIZE = 2

# Classical Runge-Kutta: where in the step each stage evaluates the slope, and its weight.
RK4_STAGE_OFFSETS = np.array([0.0, 0.5, 0.5, 1.0])
RK4_STAGE_WEIGHTS = np.array([1.0, 2.0, 2.0, 1.0])

# A float or an array of them: the geometry's transforms take either and give the same kind.
FloatOrArray = TypeVar("FloatOrArray", float, FloatArray)


@dataclass(frozen=True)
class VehicleGeometry:
    """Where the antenna sits on the body; lengths in metres."""

    wheelbase: float = 2.5
    gps_offset_forward: float = 1.25
    gps_offset_left: float = 0.0

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> VehicleGeometry:
        """The geometry named by schema values (``wheelbase``, ``gps_offset_*``)."""
        return cls(float(values["wheelbase"]), float(values["gps_offset_forward"]),
                   float(values["gps_offset_left"]))

    def rear_axle(self, x: FloatOrArray, y: FloatOrArray, phi: FloatOrArray
                  ) -> tuple[FloatOrArray, FloatOrArray]:
        """Rear-axle centre (m) of antenna positions (m) at headings ``phi`` (rad).

        Floats or arrays alike: the antenna sits at (a, b) in the body frame, so the rear
        axle is ``p - R(phi) (a, b)``; the only place this transform is written (with
        :meth:`antenna`).
        """
        a, b = self.gps_offset_forward, self.gps_offset_left
        cos_phi, sin_phi = _cos_sin(phi)
        return x - a * cos_phi + b * sin_phi, y - a * sin_phi - b * cos_phi

    def yaw_rate(self, speed: FloatOrArray, steering: FloatOrArray) -> FloatOrArray:
        """Yaw rate ``w = v tan(alpha) / L`` (rad/s); speeds (m/s), steering (rad), any shape."""
        if isinstance(steering, float | int):
            return speed * math.tan(steering) / self.wheelbase
        return speed * np.tan(steering) / self.wheelbase

    def antenna(self, rear_x: FloatOrArray, rear_y: FloatOrArray, phi: FloatOrArray
                ) -> tuple[FloatOrArray, FloatOrArray]:
        """Antenna position (m) of rear-axle centres (m) at headings ``phi`` (rad)."""
        a, b = self.gps_offset_forward, self.gps_offset_left
        cos_phi, sin_phi = _cos_sin(phi)
        return rear_x + a * cos_phi - b * sin_phi, rear_y + a * sin_phi + b * cos_phi


def _cos_sin(angle: FloatOrArray) -> tuple[FloatOrArray, FloatOrArray]:
    """Cos and sin of a float (math's, 20x cheaper than numpy's on one value) or an array."""
    if isinstance(angle, float | int):
        return math.cos(angle), math.sin(angle)
    return np.cos(angle), np.sin(angle)


def wrap_angle(angle: FloatArray | float) -> FloatArray | float:
    """Map angles (rad) into [-pi, pi): headings are compared modulo 2 pi everywhere."""
    if isinstance(angle, float):  # also numpy float64: plain float arithmetic, 10x cheaper
        return (angle + math.pi) % (2.0 * math.pi) - math.pi
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def heading_rate(control: FloatArray, geometry: VehicleGeometry) -> FloatArray:
    """Yaw rate ``w = v tan(alpha) / L`` (rad/s) of inputs ``(..., 2)``; no state enters it."""
    return geometry.yaw_rate(control[..., 0], control[..., 1])


def dynamics(state: FloatArray, control: FloatArray, geometry: VehicleGeometry) -> FloatArray:
    """Time derivative of the antenna state: the rear-axle bicycle moved to the antenna point."""
    return dynamics_and_jacobians(state, control, geometry, with_jacobians=False)[0]


def jacobians(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry
) -> tuple[FloatArray, FloatArray]:
    """Exact continuous-time Jacobians ``(df/dx, df/du)`` of :func:`dynamics`."""
    _, jac_state, jac_input = dynamics_and_jacobians(state, control, geometry)
    return jac_state, jac_input


@overload
def dynamics_and_jacobians(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry,
    with_jacobians: Literal[True] = ...,
) -> tuple[FloatArray, FloatArray, FloatArray]: ...
@overload
def dynamics_and_jacobians(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry,
    with_jacobians: Literal[False],
) -> tuple[FloatArray, None, None]: ...
def dynamics_and_jacobians(
    state: FloatArray,
    control: FloatArray,
    geometry: VehicleGeometry,
    with_jacobians: bool = True,
) -> tuple[FloatArray, FloatArray | None, FloatArray | None]:
    """``f``, ``df/dx`` and ``df/du`` in one pass, sharing the trigonometry (hot path).

    The antenna velocity is ``(v - b w) h + a w n`` with yaw rate ``w = v tan(alpha) / L``,
    heading ``h = (cos phi, sin phi)`` and its left normal ``n``.
    """
    phi = state[..., 2]
    speed, steering = control[..., 0], control[..., 1]
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    a, b, wheelbase = geometry.gps_offset_forward, geometry.gps_offset_left, geometry.wheelbase
    tan_steer = np.tan(steering)
    # The yaw rate moves the antenna along this lever direction (per rad/s).
    lever_x = -(a * sin_phi + b * cos_phi)
    lever_y = a * cos_phi - b * sin_phi
    yaw_rate = speed * tan_steer / wheelbase
    derivative = np.empty(phi.shape + (3,))
    derivative[..., 0] = speed * cos_phi + yaw_rate * lever_x
    derivative[..., 1] = speed * sin_phi + yaw_rate * lever_y
    derivative[..., 2] = yaw_rate
    if not with_jacobians:
        return derivative, None, None
    jac_state = np.zeros(phi.shape + (3, 3))
    jac_state[..., 0, 2] = -derivative[..., 1]
    jac_state[..., 1, 2] = derivative[..., 0]
    jac_input = np.empty(phi.shape + (3, 2))
    jac_input[..., 0, 0] = cos_phi + lever_x * tan_steer / wheelbase
    jac_input[..., 1, 0] = sin_phi + lever_y * tan_steer / wheelbase
    jac_input[..., 2, 0] = tan_steer / wheelbase
    dyaw_dsteer = speed / (wheelbase * np.cos(steering) ** 2)
    jac_input[..., 0, 1] = dyaw_dsteer * lever_x
    jac_input[..., 1, 1] = dyaw_dsteer * lever_y
    jac_input[..., 2, 1] = dyaw_dsteer
    return derivative, jac_state, jac_input


def euler_step(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry, step_time: float
) -> FloatArray:
    """One forward-Euler step of ``step_time`` seconds."""
    return state + step_time * dynamics(state, control, geometry)


class _Rk4Stages:
    """The four RK4 stages of one step, in complex numbers, evaluated in one vectorised pass.

    With the antenna position as ``x + i y``, its velocity is ``(v + w k) e^(i phi)``: the
    yaw rate ``w = v tan(alpha) / L`` swings the antenna offset, ``k = -b + i a`` (the offset
    ``a + i b`` turned by 90 degrees). ``w`` depends on the input only, so with the input held
    over the step stage ``i`` sees the heading ``phi + c_i dt w`` (offsets ``c = (0, 1/2,
    1/2, 1)``) and nothing else of the state: the whole step needs only the weighted sums
    ``S = sum_i m_i e^(i phi_i)`` and ``T = sum_i m_i c_i e^(i phi_i)`` (RK4 weights
    ``m = (1, 2, 2, 1)``). Few numpy calls on the horizon's arrays: this is the MPC's hot path.
    """

    def __init__(
        self, state: FloatArray, control: FloatArray, geometry: VehicleGeometry,
        step_time: float,
    ) -> None:
        state, control = np.asarray(state, dtype=float), np.asarray(control, dtype=float)
        self.step_time = step_time
        self.speed, self.steering = control[..., 0], control[..., 1]
        self.tan_steering = np.tan(self.steering)
        self.yaw_rate = self.speed * self.tan_steering / geometry.wheelbase
        batch_axes = max(state.ndim - 1, self.yaw_rate.ndim)
        stage_times = step_time * RK4_STAGE_OFFSETS.reshape((4,) + (1,) * batch_axes)
        stage_heading = state[..., 2] + stage_times * self.yaw_rate
        self.shape = stage_heading.shape[1:]  # of states and inputs broadcast together
        units = np.exp(1j * stage_heading).reshape(4, -1)
        sums = (RK4_STAGE_SUMS @ units).reshape((2,) + self.shape)
        self.unit_sum = (step_time / 6.0) * sums[0]  # dt/6 S
        self.offset = complex(-geometry.gps_offset_left, geometry.gps_offset_forward)  # k
        self.velocity_gain = self.speed + self.yaw_rate * self.offset  # v + w k
        self.displacement = self.velocity_gain * self.unit_sum  # the step's x + i y change
        self.timed_sum = (step_time**2 / 6.0) * sums[1]  # dt^2/6 T

    def next_states(self, state: FloatArray) -> FloatArray:
        """The state one step on."""
        moved = np.empty(self.shape + (STATE_SIZE,))
        moved[..., 0] = self.displacement.real
        moved[..., 1] = self.displacement.imag
        moved[..., 2] = self.step_time * self.yaw_rate
        moved += state
        return moved


# Rows give S and T of _Rk4Stages from the four stages' e^(i phi_i).
RK4_STAGE_SUMS = np.stack((RK4_STAGE_WEIGHTS, RK4_STAGE_WEIGHTS * RK4_STAGE_OFFSETS))


def rk4_step(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry, step_time: float
) -> FloatArray:
    """One classical Runge-Kutta step with the input held constant."""
    return _Rk4Stages(state, control, geometry, step_time).next_states(state)


def euler_linearization(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry, step_time: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Next state and discrete ``(A, B)`` of the forward-Euler map around ``(state, control)``."""
    derivative, jac_state, jac_input = dynamics_and_jacobians(state, control, geometry)
    jac_state *= step_time
    jac_state += np.eye(STATE_SIZE)
    return state + step_time * derivative, jac_state, step_time * jac_input


class Rk4Linearization(NamedTuple):
    """The RK4 map around ``(x, u)``: its value and the Jacobian entries that vary.

    ``A = dF/dx`` is the identity but for the position rows of its heading column: the
    heading moves the position, nothing moves the heading but the input.
    """

    next_states: FloatArray  # (..., 3)
    heading_column: FloatArray  # (..., 2): A[..., :2, 2]
    input_matrix: FloatArray  # (..., 3, 2): B = dF/du

    def state_matrix(self) -> FloatArray:
        """The full ``A`` (..., 3, 3)."""
        a_matrix = np.zeros(self.heading_column.shape[:-1] + (STATE_SIZE, STATE_SIZE))
        a_matrix[..., :, :] = np.eye(STATE_SIZE)
        a_matrix[..., :2, 2] = self.heading_column
        return a_matrix


def rk4_linearization_entries(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry, step_time: float
) -> Rk4Linearization:
    """Next state and the varying entries of ``(A, B)`` of the RK4 map (see _Rk4Stages).

    The chain rule through the stages, in the complex form: the heading row of ``B`` is
    ``dt dw/du`` and the position rows follow from ``D = (v + w k) dt/6 S``.
    """
    stages = _Rk4Stages(state, control, geometry, step_time)
    wheelbase = geometry.wheelbase
    yaw_per_speed = stages.tan_steering / wheelbase  # dw/dv (1/m)
    yaw_per_steering = stages.speed / (wheelbase * np.cos(stages.steering) ** 2)  # dw/dalpha
    # The yaw rate moves the position twice: it swings the offset (k dt/6 S) and turns every
    # later stage (i (v + w k) dt^2/6 T). The speed also moves it directly (dt/6 S).
    by_yaw = stages.offset * stages.unit_sum + 1j * stages.velocity_gain * stages.timed_sum
    by_speed = stages.unit_sum + yaw_per_speed * by_yaw
    by_steering = yaw_per_steering * by_yaw
    input_matrix = np.empty(stages.shape + (STATE_SIZE, INPUT_SIZE))
    input_matrix[..., 0, 0] = by_speed.real
    input_matrix[..., 1, 0] = by_speed.imag
    input_matrix[..., 0, 1] = by_steering.real
    input_matrix[..., 1, 1] = by_steering.imag
    input_matrix[..., 2, 0] = step_time * yaw_per_speed
    input_matrix[..., 2, 1] = step_time * yaw_per_steering
    # The heading turns the step's displacement D: d(x + i y)/dphi = i D.
    heading_column = np.empty(stages.shape + (2,))
    heading_column[..., 0] = -stages.displacement.imag
    heading_column[..., 1] = stages.displacement.real
    return Rk4Linearization(stages.next_states(state), heading_column, input_matrix)


def rk4_linearization(
    state: FloatArray, control: FloatArray, geometry: VehicleGeometry, step_time: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Next state and discrete ``(A, B)`` of the RK4 map (see rk4_linearization_entries)."""
    linearization = rk4_linearization_entries(state, control, geometry, step_time)
    return linearization.next_states, linearization.state_matrix(), linearization.input_matrix


def study_linearization(
    state: FloatArray, control: FloatArray, step_time: float
) -> tuple[FloatArray, FloatArray]:
    """The study's printed ``A(k), B(k)``, kept literally so its figures can be reproduced.

    They are a small-angle approximation of the Euler Jacobian for L = 2.5 m, a = 1.25 m,
    b = 0 (hence the constants 1/2 = a/L and 2/5 = 1/L), with a sign slip in the (1,3)
    entry: the exact entry is ``dt (-v sin phi - (v/L)(a cos phi - b sin phi) tan alpha)``.
    Geometry parameters are ignored on purpose: the printed matrices hard-code them.
    """
    phi = state[..., 2]
    speed, steering = control[..., 0], control[..., 1]
    dt = step_time
    tan_steer = np.tan(steering)
    shape = phi.shape
    a_matrix = np.broadcast_to(np.eye(3), shape + (3, 3)).copy()
    a_matrix[..., 0, 2] = speed * phi * dt - speed / 2.0 * tan_steer * dt
    a_matrix[..., 1, 2] = speed * dt - speed / 2.0 * phi * tan_steer * dt
    b_matrix = np.empty(shape + (3, 2))
    b_matrix[..., 0, 0] = np.cos(phi) * dt - steering / 2.0 * np.sin(phi) * dt
    b_matrix[..., 1, 0] = np.sin(phi) * dt + steering / 2.0 * np.cos(phi) * dt
    b_matrix[..., 2, 0] = 2.0 / 5.0 * steering * dt
    b_matrix[..., 0, 1] = -speed / 2.0 * np.sin(phi) * dt
    b_matrix[..., 1, 1] = speed / 2.0 * np.cos(phi) * dt
    b_matrix[..., 2, 1] = 2.0 / 5.0 * speed * dt
    return a_matrix, b_matrix


def constant_input_trajectory(
    initial_state: FloatArray,
    control: FloatArray,
    times: FloatArray,
    geometry: VehicleGeometry,
) -> FloatArray:
    """Exact antenna states ``(len(times), 3)`` of a robot driven by a constant input.

    The rear axle drives an arc (or a line); the antenna is rigidly attached to it. This is
    the study's reference robot, in closed form, so a horizon can start at any time.
    """
    times = np.asarray(times, dtype=float)
    x0, y0, phi0 = np.asarray(initial_state, dtype=float)
    speed, steering = float(control[0]), float(control[1])
    rear_x, rear_y = geometry.rear_axle(float(x0), float(y0), float(phi0))
    yaw_rate = geometry.yaw_rate(speed, steering)
    phi = phi0 + yaw_rate * times
    if abs(yaw_rate) < 1e-12:
        rear_x = rear_x + speed * times * np.cos(phi0)
        rear_y = rear_y + speed * times * np.sin(phi0)
    else:
        radius = speed / yaw_rate
        rear_x = rear_x + radius * (np.sin(phi) - np.sin(phi0))
        rear_y = rear_y - radius * (np.cos(phi) - np.cos(phi0))
    return np.stack((*geometry.antenna(rear_x, rear_y, phi), phi), axis=-1)
