# SPDX-License-Identifier: Apache-2.0
"""Speed limits from the stack (Nav2's ``nav2_msgs/SpeedLimit``): what they mean, how they ramp.

A limit is a percentage of the configured ``speed_limit`` or an absolute rear-axle speed (m/s);
0 means no limit (Nav2's ``NO_SPEED_LIMIT``, as its controller_server and Regulated Pure
Pursuit read it), and so does 100 %. A change of limit does not jump the bound the MPC and the
reference get: a lower limit brakes from the speed commanded at the change down to the limit at
the path's deceleration, a higher one (or none) rises at the path's acceleration, so the
robot slows and speeds up as the speed profile does before a curve, not at the hard
``acceleration_limit``. :class:`SpeedCap` is that bound over time, a value the tracker keeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.params import SCHEMA

NO_SPEED_LIMIT = 0.0  # nav2_costmap_2d's NO_SPEED_LIMIT: a limit of 0 is "no limit"
# m/s: an absolute limit above the schema's largest speed_limit is no speed of this vehicle (a
# unit slip, a percentage sent as absolute): refused like a negative one.
LARGEST_SPEED = float(next(spec.maximum for spec in SCHEMA
                           if spec.name == "speed_limit" and spec.maximum is not None))


class SpeedLimitError(ValueError):
    """A speed limit that means nothing (negative, NaN, above 100 % or LARGEST_SPEED)."""


def limit_speed(value: float, percentage: bool, speed_limit: float) -> float:
    """The rear-axle speed (m/s) a SpeedLimit asks for: ``inf`` for no limit.

    ``value`` is the message's ``speed_limit`` (percent of the configured ``speed_limit``
    (m/s) with ``percentage``, else m/s). Raises SpeedLimitError for a value that is no limit.
    """
    value = float(value)
    unit = "%" if percentage else " m/s"
    if not math.isfinite(value) or value < 0.0:
        raise SpeedLimitError(f"speed limit {value:g}{unit} is not a speed")
    if percentage and value > 100.0:
        raise SpeedLimitError(f"speed limit {value:g}% is above 100 %")
    if not percentage and value > LARGEST_SPEED:
        raise SpeedLimitError(
            f"speed limit {value:g} m/s is above {LARGEST_SPEED:g} m/s (no speed of a vehicle "
            "this controller drives: m/s expected)")
    if value == NO_SPEED_LIMIT:
        return math.inf
    return speed_limit * value / 100.0 if percentage else value


@dataclass(frozen=True)
class SpeedCap:
    """The largest rear-axle speed (m/s) allowed over time: a ramp toward ``target``.

    From ``start_speed`` at ``start_time`` (s) it moves toward ``target`` (m/s; inf: none) at
    ``rate`` (m/s^2) and stays there. The default is no limit at any time.
    """

    target: float = math.inf
    start_time: float = -math.inf
    start_speed: float = math.inf
    rate: float = 1.0

    def at(self, time: float) -> float:
        """The bound (m/s) at ``time`` (s); inf where there is none."""
        if math.isinf(self.start_speed):  # no ramp: the target from the start
            return self.target
        change = self.rate * max(time - self.start_time, 0.0)
        if self.start_speed > self.target:
            return max(self.target, self.start_speed - change)
        return min(self.target, self.start_speed + change)

    def at_times(self, times: FloatArray) -> FloatArray:
        """The bound (m/s) at each of ``times`` (s): :meth:`at`, vectorised."""
        if math.isinf(self.start_speed):
            return np.full(np.shape(times), self.target)
        change = self.rate * np.maximum(np.asarray(times, dtype=float) - self.start_time, 0.0)
        if self.start_speed > self.target:
            return np.maximum(self.target, self.start_speed - change)
        return np.minimum(self.target, self.start_speed + change)

    def toward(self, target: float, time: float, speed: float, deceleration: float,
               acceleration: float) -> SpeedCap:
        """The cap after a new ``target`` (m/s) at ``time`` (s), commanding ``speed`` (m/s).

        Lower: from the smaller of the bound now and ``speed`` down at ``deceleration``
        (m/s^2); at once when the robot is already slower. Higher: from the bound now up at
        ``acceleration``. At an unknown time (no step yet, nothing driven) at once.
        """
        if not math.isfinite(time):
            return SpeedCap(target)
        current = self.at(time)
        if target < current:
            start = min(current, speed)
            if start <= target:
                return SpeedCap(target)
            return SpeedCap(target, time, start, deceleration)
        if math.isinf(current):
            return SpeedCap(target)
        return SpeedCap(target, time, current, acceleration)

    def bounds(self, time: float, steps: int, step_time: float, ceiling: float
               ) -> FloatArray | None:
        """Bounds (steps,) (m/s) on the inputs of a horizon from ``time`` (s); None: none binds.

        Input k acts from ``time + k step_time``; ``ceiling`` is the configured speed_limit,
        which binds anyway. The cap is monotonic, so its ends say whether it binds at all.
        """
        end = time + (steps - 1) * step_time
        if self.at(time) >= ceiling and self.at(end) >= ceiling:
            return None
        starts = time + step_time * np.arange(steps, dtype=float)
        bounds: FloatArray = np.minimum(self.at_times(starts), ceiling)
        return bounds


NO_CAP = SpeedCap()


@dataclass(frozen=True)
class LowerCap:
    """The lower of two caps at each time: the stack's speed limit and the collision stop.

    Reads as a :class:`SpeedCap` does for the reference and the MPC's bounds.
    """

    first: SpeedCap
    second: SpeedCap

    def at(self, time: float) -> float:
        """The bound (m/s) at ``time`` (s)."""
        return min(self.first.at(time), self.second.at(time))

    def at_times(self, times: FloatArray) -> FloatArray:
        """The bound (m/s) at each of ``times`` (s)."""
        lower: FloatArray = np.minimum(self.first.at_times(times), self.second.at_times(times))
        return lower

    def bounds(self, time: float, steps: int, step_time: float, ceiling: float
               ) -> FloatArray | None:
        """Bounds (steps,) (m/s) of a horizon from ``time`` (s); None: neither binds."""
        first = self.first.bounds(time, steps, step_time, ceiling)
        second = self.second.bounds(time, steps, step_time, ceiling)
        if first is None or second is None:
            return second if first is None else first
        lower: FloatArray = np.minimum(first, second)
        return lower


# What the reference and the MPC's bounds read a speed cap as: one cap, or the lower of two.
SpeedBound = SpeedCap | LowerCap
