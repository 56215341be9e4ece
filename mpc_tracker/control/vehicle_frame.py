# SPDX-License-Identifier: Apache-2.0
"""The vehicle frame: the antenna's and the rear axle's poses and twists, one from the other.

The GPS antenna sits at (a, b) = (gps_offset_forward, gps_offset_left) in the body frame, its
frame parallel to base_link (the rear-axle centre); the model's input is [v, alpha], the rear
axle's speed (m/s) and the steering angle (rad), with yaw rate v tan(alpha) / L. The
controller, the simulator, the bags and the evaluation convert through these functions only.
"""

from __future__ import annotations

import math

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.model import VehicleGeometry

# m/s: below this speed a twist's yaw rate carries no steering angle (omega = v tan(alpha) / L
# is 0 whatever alpha is), so a conversion keeps the steering it had.
STANDSTILL_SPEED = 1e-6


def steering_of(speed: float, yaw_rate: float, wheelbase: float, standstill: float) -> float:
    """Steering angle atan(omega L / v) (rad); ``standstill`` where |v| < STANDSTILL_SPEED."""
    if abs(speed) < STANDSTILL_SPEED:
        return standstill
    return math.atan(yaw_rate * wheelbase / speed)


def antenna_motion(forward_speed: float, yaw_rate: float, geometry: VehicleGeometry
                   ) -> FloatArray:
    """[v, alpha] from the antenna frame's forward speed (m/s) and the yaw rate (rad/s).

    The antenna moves at ``(v - b w, a w)`` in vehicle axes, so ``v = linear.x + b w``.
    """
    speed = forward_speed + geometry.gps_offset_left * yaw_rate
    return np.array([speed, steering_of(speed, yaw_rate, geometry.wheelbase, 0.0)])


def antenna_twist(motion: FloatArray, geometry: VehicleGeometry) -> tuple[float, float, float]:
    """(linear.x, linear.y, angular.z) of the antenna frame for the input [v, alpha]."""
    speed, steering = float(motion[0]), float(motion[1])
    return antenna_frame_twist(speed, geometry.yaw_rate(speed, steering), geometry)


def antenna_frame_twist(speed: float, yaw_rate: float, geometry: VehicleGeometry
                        ) -> tuple[float, float, float]:
    """(linear.x, linear.y, angular.z) of the antenna frame at rear-axle speed and yaw rate.

    ``speed`` in m/s, ``yaw_rate`` in rad/s: the antenna moves at ``(v - b w, a w)`` in
    vehicle axes.
    """
    return (speed - geometry.gps_offset_left * yaw_rate, geometry.gps_offset_forward * yaw_rate,
            yaw_rate)


def antenna_of_base(state: FloatArray, twist: tuple[float, float, float],
                    geometry: VehicleGeometry) -> tuple[FloatArray, tuple[float, float, float]]:
    """The antenna's pose and twist from the rear-axle centre's (base_link odometry).

    The antenna sits at (a, b) in the body frame and its frame is parallel to base_link, so
    its position is ``p + R(phi) (a, b)`` and its twist ``(vx - b w, vy + a w, w)``: for a
    rear-axle twist (v, 0, w) that is (v - b w, a w, w), the model's antenna velocity.
    """
    a, b = geometry.gps_offset_forward, geometry.gps_offset_left
    x, y, phi = (float(value) for value in state)
    vx, vy, yaw_rate = (float(value) for value in twist)
    return (np.array([*geometry.antenna(x, y, phi), phi]),
            (vx - b * yaw_rate, vy + a * yaw_rate, yaw_rate))


def base_of_antenna(state: FloatArray, twist: tuple[float, float, float],
                    geometry: VehicleGeometry) -> tuple[FloatArray, tuple[float, float, float]]:
    """The rear-axle centre's pose and twist from the antenna's (inverse of antenna_of_base)."""
    a, b = geometry.gps_offset_forward, geometry.gps_offset_left
    x, y, phi = (float(value) for value in state)
    vx, vy, yaw_rate = (float(value) for value in twist)
    return (np.array([*geometry.rear_axle(x, y, phi), phi]),
            (vx + b * yaw_rate, vy - a * yaw_rate, yaw_rate))
