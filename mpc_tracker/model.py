# SPDX-License-Identifier: Apache-2.0
"""Kinematics of a car-like robot seen from its GPS antenna, and their discretisations.

State ``x = [x, y, phi]``: antenna position (m, ENU) and heading (rad).
Input ``u = [v, alpha]``: rear-axle speed (m/s) and front steering angle (rad).
All functions broadcast over leading axes, so a whole horizon is linearised in one call:
states ``(..., 3)`` and inputs ``(..., 2)`` give Jacobians ``(..., 3, 3)`` and ``(..., 3, 2)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STATE_SIZE = 3
INPUT_SIZE = 2

# Classical Runge-Kutta: where in the step each stage evaluates the slope, and its weight.
RK4_STAGE_OFFSETS = np.array([0.0, 0.5, 0.5, 1.0])
RK4_STAGE_WEIGHTS = np.array([1.0, 2.0, 2.0, 1.0])


@dataclass(frozen=True)
class VehicleGeometry:
    """Where the antenna sits on the body; lengths in metres."""

    wheelbase: float = 2.5
    gps_offset_forward: float = 1.25
    gps_offset_left: float = 0.0


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Map angles (rad) into [-pi, pi): headings are compared modulo 2 pi everywhere."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def heading_rate(control: np.ndarray, geometry: VehicleGeometry) -> np.ndarray:
    """Yaw rate ``w = v tan(alpha) / L`` (rad/s) of inputs ``(..., 2)``; no state enters it."""
    return control[..., 0] * np.tan(control[..., 1]) / geometry.wheelbase


def dynamics(state: np.ndarray, control: np.ndarray, geometry: VehicleGeometry) -> np.ndarray:
    """Time derivative of the antenna state: the rear-axle bicycle moved to the antenna point."""
    return dynamics_and_jacobians(state, control, geometry, with_jacobians=False)[0]


def jacobians(
    state: np.ndarray, control: np.ndarray, geometry: VehicleGeometry
) -> tuple[np.ndarray, np.ndarray]:
    """Exact continuous-time Jacobians ``(df/dx, df/du)`` of :func:`dynamics`."""
    _, jac_state, jac_input = dynamics_and_jacobians(state, control, geometry)
    return jac_state, jac_input


def dynamics_and_jacobians(
    state: np.ndarray,
    control: np.ndarray,
    geometry: VehicleGeometry,
    with_jacobians: bool = True,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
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
    state: np.ndarray, control: np.ndarray, geometry: VehicleGeometry, step_time: float
) -> np.ndarray:
    """One forward-Euler step of ``step_time`` seconds."""
    return state + step_time * dynamics(state, control, geometry)


class _Rk4Stages:
    """The four RK4 stages of one step, evaluated in one vectorised call.

    The yaw rate ``w`` depends on the input only, so with the input held over the step,
    stage ``i`` sees the heading ``phi + c_i dt w`` (offsets ``c = (0, 1/2, 1/2, 1)``) and the
    slopes depend on nothing else of the state: the stage positions need not be formed.
    Arrays carry the stage as their first axis.
    """

    def __init__(
        self,
        state: np.ndarray,
        control: np.ndarray,
        geometry: VehicleGeometry,
        step_time: float,
        with_jacobians: bool,
    ) -> None:
        state, control = np.asarray(state, dtype=float), np.asarray(control, dtype=float)
        shape = np.broadcast_shapes(state.shape[:-1], control.shape[:-1])
        self.count = len(RK4_STAGE_OFFSETS)
        self.time = step_time * RK4_STAGE_OFFSETS.reshape((self.count,) + (1,) * len(shape))
        stage_states = np.empty((self.count,) + shape + (STATE_SIZE,))
        stage_states[...] = state  # positions as at the start: they do not enter the slopes
        stage_states[..., 2] += self.time * heading_rate(control, geometry)
        self.slopes, self.jac_state, self.jac_input = dynamics_and_jacobians(
            stage_states, control, geometry, with_jacobians
        )
        self.weights = (step_time / 6.0) * RK4_STAGE_WEIGHTS  # dt/6 (1, 2, 2, 1)

    def weighted_sum(self, values: np.ndarray) -> np.ndarray:
        """``dt/6 sum_i m_i values_i`` over the stage axis."""
        return (self.weights @ values.reshape(self.count, -1)).reshape(values.shape[1:])


def rk4_step(
    state: np.ndarray, control: np.ndarray, geometry: VehicleGeometry, step_time: float
) -> np.ndarray:
    """One classical Runge-Kutta step with the input held constant."""
    state = np.asarray(state, dtype=float)
    stages = _Rk4Stages(state, control, geometry, step_time, with_jacobians=False)
    return state + stages.weighted_sum(stages.slopes)


def euler_linearization(
    state: np.ndarray, control: np.ndarray, geometry: VehicleGeometry, step_time: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Next state and discrete ``(A, B)`` of the forward-Euler map around ``(state, control)``."""
    derivative, jac_state, jac_input = dynamics_and_jacobians(state, control, geometry)
    jac_state *= step_time
    jac_state += np.eye(STATE_SIZE)
    return state + step_time * derivative, jac_state, step_time * jac_input


def rk4_linearization(
    state: np.ndarray, control: np.ndarray, geometry: VehicleGeometry, step_time: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Next state and discrete ``(A, B)`` of the RK4 map, by the chain rule through its stages.

    The model keeps the chain rule short: only the heading enters the slopes, and stage ``i``
    sees the heading ``phi + c_i dt w`` (see :class:`_Rk4Stages`). With ``J_i = df/dx`` at
    stage ``i`` (non-zero only in column 2, rows 0 and 1) and ``g = dw/du`` (the last row of
    ``df/du``, the same at every stage):

        A = I + dt/6 sum_i m_i J_i
        B = dt/6 sum_i m_i (df/du_i + c_i dt J_i[:, 2] g)

    with RK4 weights ``m = (1, 2, 2, 1)`` and stage offsets ``c = (0, 1/2, 1/2, 1)``.
    """
    state = np.asarray(state, dtype=float)
    stages = _Rk4Stages(state, control, geometry, step_time, with_jacobians=True)
    jac_state, jac_input = stages.jac_state, stages.jac_input
    # The stage heading moves with the input through c_i dt w: the chain-rule term of B.
    jac_input += stages.time[..., None, None] * jac_state[..., :, 2:] * jac_input[..., 2:, :]
    return (
        state + stages.weighted_sum(stages.slopes),
        np.eye(STATE_SIZE) + stages.weighted_sum(jac_state),
        stages.weighted_sum(jac_input),
    )


def study_linearization(
    state: np.ndarray, control: np.ndarray, step_time: float
) -> tuple[np.ndarray, np.ndarray]:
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
    initial_state: np.ndarray,
    control: np.ndarray,
    times: np.ndarray,
    geometry: VehicleGeometry,
) -> np.ndarray:
    """Exact antenna states ``(len(times), 3)`` of a robot driven by a constant input.

    The rear axle drives an arc (or a line); the antenna is rigidly attached to it. This is
    the study's reference robot, in closed form, so a horizon can start at any time.
    """
    times = np.asarray(times, dtype=float)
    x0, y0, phi0 = np.asarray(initial_state, dtype=float)
    speed, steering = float(control[0]), float(control[1])
    a, b = geometry.gps_offset_forward, geometry.gps_offset_left
    rear_x = x0 - a * np.cos(phi0) + b * np.sin(phi0)
    rear_y = y0 - a * np.sin(phi0) - b * np.cos(phi0)
    yaw_rate = speed * math.tan(steering) / geometry.wheelbase
    phi = phi0 + yaw_rate * times
    if abs(yaw_rate) < 1e-12:
        rear_x = rear_x + speed * times * np.cos(phi0)
        rear_y = rear_y + speed * times * np.sin(phi0)
    else:
        radius = speed / yaw_rate
        rear_x = rear_x + radius * (np.sin(phi) - np.sin(phi0))
        rear_y = rear_y - radius * (np.cos(phi) - np.cos(phi0))
    return np.stack(
        (
            rear_x + a * np.cos(phi) - b * np.sin(phi),
            rear_y + a * np.sin(phi) + b * np.cos(phi),
            phi,
        ),
        axis=-1,
    )
