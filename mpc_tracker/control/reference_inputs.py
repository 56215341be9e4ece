# SPDX-License-Identifier: Apache-2.0
"""Reference inputs between reference states: the constant input of each step's arc."""

from __future__ import annotations

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.model import VehicleGeometry

__all__ = ["secant_inputs", "secant_speed_steering"]


def secant_inputs(
    states: FloatArray,
    step_time: float,
    geometry: VehicleGeometry,
    fallback_steering: FloatArray,
) -> FloatArray:
    """Constant inputs ``(N, 2)`` that carry each antenna state to the next in ``step_time``.

    A constant input moves the rear axle along an arc of heading change ``dphi``; the chord
    between the rear-axle positions then has length ``2 r sin(dphi / 2)``. Inverting that
    gives the speed and steering of each step, so the MPC's model residual
    ``F(x_r,k, u_r,k) - x_r,k+1`` is only the (second-order) misalignment of the chord.
    Where the reference does not move the steering is ``fallback_steering`` (N,).
    """
    speed, steering = secant_speed_steering(
        states[:, 0], states[:, 1], states[:, 2], step_time, geometry, fallback_steering)
    inputs = np.empty((len(speed), 2))
    inputs[:, 0], inputs[:, 1] = speed, steering
    return inputs


def secant_speed_steering(
    x: FloatArray,
    y: FloatArray,
    phi: FloatArray,
    step_time: float,
    geometry: VehicleGeometry,
    fallback_steering: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """:func:`secant_inputs` of states given as columns: speeds (N,) and steering (N,).

    Called every control step on ~10 rows, where each numpy call costs more than its
    arithmetic: one-dimensional columns, masked ufuncs (``where=``) instead of boolean-index
    copies, and differences by slicing (np.diff's own overhead is most of its cost here).
    """
    wheelbase = geometry.wheelbase
    rear_x, rear_y = geometry.rear_axle(x, y, phi)
    chord_x, chord_y = rear_x[1:] - rear_x[:-1], rear_y[1:] - rear_y[:-1]
    turn = phi[1:] - phi[:-1]
    half = 0.5 * turn
    mid = phi[:-1] + half
    # arc / chord = half / sin(half); 1 on a straight.
    ratio = np.divide(half, np.sin(half), out=np.ones(len(half)), where=np.abs(half) > 1e-9)
    arc = np.hypot(chord_x, chord_y) * ratio
    forward = chord_x * np.cos(mid) + chord_y * np.sin(mid) >= 0.0
    speed = np.where(forward, arc / step_time, 0.0)
    moving = arc > 1e-9
    steering = np.array(fallback_steering, dtype=float)  # a copy: the fallback is kept
    curvature = np.divide(wheelbase * turn, arc, out=np.zeros(len(arc)), where=moving)
    np.arctan(curvature, out=steering, where=moving)
    return speed, steering
