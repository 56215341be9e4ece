# SPDX-License-Identifier: Apache-2.0
"""Speed along a path: cruise speed, lateral-acceleration limit, acceleration limits, stop.

The profile is the antenna's speed ``w(s)`` (m/s) at each sample of arc length ``s``: the
largest speed that respects every cap at every sample and changes no faster than the
acceleration and deceleration limits allow (``w^2`` changes by at most ``2 a ds``). An open
path ends at rest; a closed path's profile is periodic.

With a speed loop of time constant ``tau`` (``speed_time_constant`` > 0: the actual speed
follows the command as ``dv/dt = (v_c - v) / tau``) the profile is one the lagged car can
follow with a command that never drops below zero: braking can be no harder than ``v / tau``
(the command at zero), so below ``deceleration * tau`` the speed falls linearly with the
distance left, ``w = d / tau``, and a car stopped by a zero command at ``d`` (the goal
tolerance) rolls on onto the point. The start from rest (:func:`ramp_speed`, a cap in time)
is the lagged car's speed under a command ramping at the acceleration limit. ``tau`` = 0 is
the profile without the lag.
"""

from __future__ import annotations

import math

import numpy as np

from mpc_tracker.control.arrays import FloatArray


def curvature_speed_cap(curvature: FloatArray, lateral_acceleration: float) -> FloatArray:
    """``sqrt(a_lat / |kappa|)`` (m/s), infinite on straights."""
    magnitude = np.abs(np.asarray(curvature, dtype=float))
    with np.errstate(divide="ignore"):
        return np.where(magnitude > 1e-9, np.sqrt(lateral_acceleration / magnitude), np.inf)


def speed_profile(
    s: FloatArray,
    cruise_speed: float,
    caps: FloatArray | None = None,
    acceleration: float = 1.0,
    deceleration: float = 1.0,
    closed: bool = False,
    start_speed: float | None = None,
    end_speed: float = 0.0,
    speed_time_constant: float = 0.0,
) -> FloatArray:
    """Speed ``(M,)`` (m/s) at the samples ``s`` (M,) (m).

    ``caps`` (M,) are per-sample upper bounds (lateral acceleration, steering rate, speed
    limit); ``start_speed`` None leaves the start free (the caller ramps up from rest),
    ``end_speed`` applies to open paths; ``speed_time_constant`` (s) bounds the braking by
    the speed loop's lag (module docstring; 0: no lag).
    """
    s = np.asarray(s, dtype=float)
    speed: FloatArray = np.full(s.shape, float(cruise_speed))
    if caps is not None:
        speed = np.minimum(speed, np.nan_to_num(np.asarray(caps, dtype=float), nan=0.0))
    speed = np.maximum(speed, 0.0)
    steps = np.diff(s)
    lag = max(float(speed_time_constant), 0.0)
    if closed:
        return _periodic(speed, steps, acceleration, deceleration, lag)
    speed[-1] = min(speed[-1], end_speed)
    if start_speed is not None:
        speed[0] = min(speed[0], start_speed)
    _backward(speed, steps, deceleration, lag)
    _forward(speed, steps, acceleration)
    return speed


def _forward(speed: FloatArray, steps: FloatArray, acceleration: float) -> None:
    for i in range(1, len(speed)):
        reachable = math.sqrt(speed[i - 1] ** 2 + 2.0 * acceleration * steps[i - 1])
        if speed[i] > reachable:
            speed[i] = reachable


def braking_reach(after: float, step: float, deceleration: float,
                  speed_time_constant: float = 0.0) -> float:
    """The largest speed (m/s) from which ``step`` m of braking end at ``after`` m/s.

    Braking at ``deceleration`` (m/s^2), or with a speed loop of ``speed_time_constant``
    (s) at no more than ``w / tau``: at a zero command the speed falls by 1 / tau per metre.
    """
    knee = deceleration * speed_time_constant  # m/s below which the lag bounds the braking
    if after < knee:
        linear = (knee - after) * speed_time_constant  # m of braking at the zero command
        if step <= linear:
            return after + step / speed_time_constant
        after, step = knee, step - linear
    return math.sqrt(after**2 + 2.0 * deceleration * step)


def _backward(speed: FloatArray, steps: FloatArray, deceleration: float, lag: float) -> None:
    for i in range(len(speed) - 2, -1, -1):
        reachable = braking_reach(speed[i + 1], steps[i], deceleration, lag)
        if speed[i] > reachable:
            speed[i] = reachable


def _periodic(
    speed: FloatArray, steps: FloatArray, acceleration: float, deceleration: float, lag: float
) -> FloatArray:
    """Both passes over three laps; the middle lap is the periodic profile."""
    laps = np.concatenate((speed[:-1], speed[:-1], speed))
    lap_steps = np.concatenate((steps, steps, steps))
    _backward(laps, lap_steps, deceleration, lag)
    _forward(laps, lap_steps, acceleration)
    count = len(speed) - 1
    middle = laps[count : 2 * count + 1].copy()
    middle[-1] = middle[0]
    return middle


def ramp_speed(elapsed: float, acceleration: float, speed_time_constant: float = 0.0) -> float:
    """Speed (m/s) of the start from rest ``elapsed`` s after it began.

    ``acceleration * elapsed``; with a speed loop of ``speed_time_constant`` (s) the speed
    a first-order lag reaches under that ramp as its command,
    ``a (t - tau (1 - exp(-t / tau)))``: it starts with no acceleration and follows the
    command's ramp ``tau`` behind, so its command never steps.
    """
    if speed_time_constant <= 0.0:
        return acceleration * elapsed
    if elapsed <= 0.0:
        return 0.0
    return acceleration * (elapsed + speed_time_constant * math.expm1(-elapsed
                                                                       / speed_time_constant))


def ramp_elapsed(speed: float, acceleration: float, speed_time_constant: float = 0.0) -> float:
    """Time (s) since the start from rest at which :func:`ramp_speed` is ``speed`` (m/s)."""
    if speed_time_constant <= 0.0:
        return speed / acceleration
    if speed <= 0.0:
        return 0.0
    low, high = speed / acceleration, speed / acceleration + speed_time_constant
    for _ in range(60):  # bisection: the ramp's speed rises with time, and ends in the bracket
        middle = 0.5 * (low + high)
        if ramp_speed(middle, acceleration, speed_time_constant) < speed:
            low = middle
        else:
            high = middle
    return 0.5 * (low + high)


def travel_time(s: FloatArray, speed: FloatArray) -> FloatArray:
    """Time (s) to reach each sample from the first, at constant acceleration in between."""
    steps = np.diff(np.asarray(s, dtype=float))
    mean = 0.5 * (speed[:-1] + speed[1:])
    with np.errstate(divide="ignore"):
        durations = np.where(mean > 1e-9, steps / np.maximum(mean, 1e-9), np.inf)
    return np.concatenate(([0.0], np.cumsum(durations)))
