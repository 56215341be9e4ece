# SPDX-License-Identifier: Apache-2.0
"""Baseline path trackers to compare the MPC against: pure pursuit and Stanley.

References to beat, not products. Both drive the speed of the same path reference as the
MPC (its profile, ramp, goal and warnings) and steer by their textbook laws, applied to the
true vehicle points: pure pursuit steers the rear axle towards a point of the antenna path
a speed-scaled lookahead ahead; Stanley steers the front axle onto it. Steering is clipped
to the steering limit and moved no faster than the steering-rate limit.
"""

from __future__ import annotations

import math

import numpy as np

from mpc_tracker.control.model import wrap_angle
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.path_progress import START, PathProgress
from mpc_tracker.control.reference import PathReference, ReferenceHorizon
from mpc_tracker.control.tracker import TrackingStep


class _Baseline:
    """Speed from the path reference, steering from a geometric law (subclasses)."""

    def __init__(self, settings: MpcSettings, reference: PathReference) -> None:
        self.settings = settings
        self.reference = reference
        self.previous_command: np.ndarray | None = None
        self.progress: PathProgress = START  # along the reference, as MpcTracker keeps it

    def start_from(self, command: np.ndarray | None) -> None:
        """Declare the input the vehicle applies now (the steering rate starts from it).

        Progress along the path is kept, as :meth:`MpcTracker.start_from` keeps it.
        """
        self.previous_command = None if command is None else np.asarray(command, dtype=float)

    def rear_axle(self, state: np.ndarray) -> np.ndarray:
        """Rear-axle centre (2,) of the antenna state (3,)."""
        geometry = self.settings.geometry
        cos_phi, sin_phi = math.cos(state[2]), math.sin(state[2])
        a, b = geometry.gps_offset_forward, geometry.gps_offset_left
        return np.array([state[0] - a * cos_phi + b * sin_phi,
                         state[1] - a * sin_phi - b * cos_phi])

    def step(self, time: float, state: np.ndarray) -> TrackingStep:
        """Command for the measured antenna ``state`` (3,) at ``time`` (s)."""
        settings = self.settings
        state = np.asarray(state, dtype=float)
        horizon = self.reference.horizon(time, state, 2, settings.step_time, self.progress)
        self.progress = horizon.progress
        steering_now = 0.0 if self.previous_command is None else float(self.previous_command[1])
        if horizon.warning or horizon.goal_reached:
            status = "reference_warning" if horizon.warning else "goal_reached"
            return self._commit(time, 0.0, steering_now, horizon, status,
                                horizon.warning or "goal reached")
        speed = float(horizon.inputs[0, 0])
        steering = self.steering(state, horizon.progress_m, speed)
        limit = settings.steering_limit
        steering = min(max(steering, -limit), limit)
        if self.previous_command is not None:
            turn = settings.steering_rate_limit * settings.step_time
            steering = min(max(steering, steering_now - turn), steering_now + turn)
        return self._commit(time, speed, steering, horizon, "solved", "")

    def steering(self, state: np.ndarray, progress: float, speed: float) -> float:
        """Steering angle (rad) of the law; ``progress`` is the antenna's arc length (m)."""
        raise NotImplementedError

    def _commit(self, time: float, speed: float, steering: float,
                horizon: ReferenceHorizon, status: str, message: str) -> TrackingStep:
        command = np.array([speed, steering])
        self.previous_command = command
        return TrackingStep(time, command, None, horizon, status, message)


class PurePursuit(_Baseline):
    """Pure pursuit of the rear axle: lookahead ``gain * v + minimum`` (m) on the path."""

    def __init__(self, settings: MpcSettings, reference: PathReference,
                 lookahead_gain: float = 0.1, minimum_lookahead: float = 2.0) -> None:
        super().__init__(settings, reference)
        self.lookahead_gain = lookahead_gain  # s
        self.minimum_lookahead = minimum_lookahead  # m

    def steering(self, state: np.ndarray, progress: float, speed: float) -> float:
        """``atan(2 L sin(eta) / Ld)`` towards the first path point ``Ld`` from the rear axle."""
        rear = self.rear_axle(state)
        lookahead = self.lookahead_gain * speed + self.minimum_lookahead
        reach = 2.0 * lookahead + 2.0 * abs(self.settings.geometry.gps_offset_forward)
        s = progress + np.linspace(0.0, reach, 200)
        points = self.reference.position_at(s)
        beyond = np.nonzero(np.hypot(*(points - rear).T) >= lookahead)[0]
        target = points[beyond[0]] if beyond.size else points[-1]
        eta = math.atan2(target[1] - rear[1], target[0] - rear[0]) - state[2]
        distance = max(math.hypot(*(target - rear)), 1e-6)
        return math.atan2(2.0 * self.settings.geometry.wheelbase * math.sin(eta), distance)


class Stanley(_Baseline):
    """Stanley: heading error plus ``atan(k e / (v + softening))`` of the front axle."""

    def __init__(self, settings: MpcSettings, reference: PathReference, gain: float = 0.5,
                 softening: float = 0.5) -> None:
        super().__init__(settings, reference)
        self.gain = gain  # 1/s
        self.softening = softening  # m/s

    def steering(self, state: np.ndarray, progress: float, speed: float) -> float:
        """Steer the front axle onto the path and along its tangent."""
        wheelbase = self.settings.geometry.wheelbase
        front = self.rear_axle(state) + wheelbase * np.array([math.cos(state[2]),
                                                              math.sin(state[2])])
        arc, _ = self.reference.nearest(front, progress - 2.0, progress + 2.0 * wheelbase + 5.0)
        foot = self.reference.position_at(np.array([arc]))[0]
        tangent = float(self.reference.tangent_at(np.array([arc]))[0])
        offset = front - foot
        left_error = -math.sin(tangent) * offset[0] + math.cos(tangent) * offset[1]
        heading_error = float(wrap_angle(tangent - state[2]))
        return heading_error - math.atan2(self.gain * left_error, speed + self.softening)


BASELINES = {"pure_pursuit": PurePursuit, "stanley": Stanley}
