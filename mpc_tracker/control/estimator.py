# SPDX-License-Identifier: Apache-2.0
"""The state to plan from: GPS filtered with the model, carried over the actuation delay."""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from mpc_tracker.control.actuated_model import ActuatedModel, servo_pieces, stage_step
from mpc_tracker.control.model import VehicleGeometry, rk4_step, wrap_angle


class StateEstimator:
    """What the vehicle will be doing when the next command acts, from GPS and commands sent.

    Keeps the commands sent with their times. A command sent at ``t_i`` acts from
    ``t_i + delay`` until the next one does (before any, the ``reset`` input or standstill).
    :meth:`propagate` integrates the model (RK4, steps of at most ``step_time``) through
    them. With ``filter_time`` > 0 each measurement is blended with the state predicted
    from the previous estimate, ``x = x_pred + (1 - exp(-dt / filter_time)) (z - x_pred)``:
    GPS noise is averaged over about ``filter_time`` seconds while the model carries the
    motion, so the estimate does not lag. A measurement more than ``RESET_DISTANCE_M`` or
    ``RESET_HEADING`` from the prediction (a jump, a new start), or more than ``RESET_GAP_S``
    after the previous one, replaces the estimate.

    With an :class:`ActuatedModel` the state carries the wheels' actual steering angle as a
    fourth entry, predicted through the servo (lag and rate limit) from the commands: the
    prediction then moves as the vehicle does, so blending does not bias the pose while the
    wheels lag. With ``disturbance_time_constant`` > 0 it also learns a slow disturbance
    [lateral velocity (m/s), yaw rate (rad/s)] from the innovations, as an integrator
    ``d += (g / T_d) nu`` (``g`` the blend gain, ``nu`` the lateral and heading innovation):
    what the model keeps missing, in steady state, is what it then predicts.
    """

    DISTURBANCE_LIMITS = np.array([1.0, 0.3])  # m/s, rad/s: beyond this it is no offset

    RESET_DISTANCE_M = 1.0
    RESET_HEADING = 0.5  # rad
    RESET_GAP_S = 1.0  # a longer gap between measurements starts over (bounded work)

    def __init__(
        self, geometry: VehicleGeometry, step_time: float, delay: float = 0.0,
        filter_time: float = 0.0, model: ActuatedModel | None = None,
        disturbance_time_constant: float = 0.0,
    ) -> None:
        self.geometry = geometry
        self.step_time = step_time
        self.delay = max(float(delay), 0.0)  # s
        self.filter_time = max(float(filter_time), 0.0)  # s
        self._sent: deque[tuple[float, np.ndarray]] = deque()  # (time sent, command)
        self._estimate: np.ndarray | None = None
        self._estimate_time = 0.0
        self.model = model
        self.disturbance_time_constant = max(float(disturbance_time_constant), 0.0)
        self.disturbance = np.zeros(2)  # [d_y (m/s), d_w (rad/s)]
        self._steering = 0.0  # rad, the wheels' angle at the start of the commands kept

    def reset(self, command: np.ndarray | None = None) -> None:
        """Forget commands and estimate; ``command`` is the input acting now, if known."""
        self._sent.clear()
        if command is not None:
            self._sent.append((-math.inf, np.asarray(command, dtype=float)))
        self._estimate = None
        self.disturbance = np.zeros(2)
        self._steering = 0.0 if command is None else float(command[1])

    def record(self, time: float, command: np.ndarray) -> None:
        """A command sent at ``time`` (s)."""
        self._sent.append((time, np.array(command, dtype=float)))

    def _acting(self, at: float) -> np.ndarray:
        acting = np.zeros(2)
        for sent_at, command in self._sent:
            if sent_at + self.delay > at + 1e-9:
                break
            acting = command
        return acting

    def propagate(self, state: np.ndarray, start: float, end: float) -> np.ndarray:
        """The antenna ``state`` at ``start`` carried to ``end`` (s) by the commands acting."""
        changes = sorted(t_i + self.delay for t_i, _ in self._sent
                         if start + 1e-9 < t_i + self.delay < end - 1e-9)
        if self.model is not None:
            return self._propagate_actuated(state, start, [*changes, end])
        predicted = np.asarray(state, dtype=float).copy()
        clock = start
        for until in [*changes, end]:
            span = until - clock
            if span > 1e-12:
                control = self._acting(clock)
                pieces = max(int(math.ceil(span / self.step_time - 1e-9)), 1)
                for _ in range(pieces):
                    predicted = rk4_step(predicted, control, self.geometry, span / pieces)
            clock = until
        return predicted

    def _propagate_actuated(self, state: np.ndarray, start: float, until: list[float]
                            ) -> np.ndarray:
        """:meth:`propagate` with the servo: pose and actual steering (4,), disturbance on."""
        model = self.model
        assert model is not None
        predicted = np.asarray(state, dtype=float).copy()
        pose, steering = predicted[:3], float(predicted[3])
        clock = start
        for change in until:
            control = self._acting(clock)
            while change - clock > 1e-12:
                span = min(self.step_time, change - clock)
                for duration, stages, end in servo_pieces(model, steering, float(control[1]),
                                                          span):
                    pose = stage_step(model, pose, float(control[0]), stages, duration,
                                      self.disturbance)
                    steering = end
                clock += span
            clock = change
        return np.array([*pose, steering])

    def _prune(self, time: float) -> None:
        """Drop commands that stopped acting before ``time``."""
        sent = self._sent
        while len(sent) > 1 and sent[1][0] + self.delay <= time + 1e-9:
            sent.popleft()

    def estimate(self, time: float, measured: np.ndarray) -> np.ndarray:
        """Filtered antenna state at ``time`` (the measurement itself without filtering)."""
        measured = np.asarray(measured, dtype=float)
        if self.model is not None:
            return self._estimate_actuated(time, measured)
        previous, previous_time = self._estimate, self._estimate_time
        estimate = measured
        if (self.filter_time > 0.0 and previous is not None
                and previous_time <= time <= previous_time + self.RESET_GAP_S):
            predicted = self.propagate(previous, previous_time, time)
            innovation = measured - predicted
            innovation[2] = float(wrap_angle(innovation[2]))
            if (math.hypot(innovation[0], innovation[1]) <= self.RESET_DISTANCE_M
                    and abs(innovation[2]) <= self.RESET_HEADING):
                gain = 1.0 - math.exp(-(time - previous_time) / self.filter_time)
                estimate = predicted + gain * innovation
        self._prune(min(time, previous_time) if previous is not None else time)
        self._estimate, self._estimate_time = estimate, time
        return estimate

    def _estimate_actuated(self, time: float, measured: np.ndarray) -> np.ndarray:
        """:meth:`estimate` with the actual steering (4,) and the disturbance learnt."""
        previous, previous_time = self._estimate, self._estimate_time
        estimate = None
        if previous is not None and previous_time <= time <= previous_time + self.RESET_GAP_S:
            predicted = self.propagate(previous, previous_time, time)
            innovation = measured - predicted[:3]
            innovation[2] = float(wrap_angle(innovation[2]))
            if (math.hypot(innovation[0], innovation[1]) <= self.RESET_DISTANCE_M
                    and abs(innovation[2]) <= self.RESET_HEADING):
                elapsed = time - previous_time
                gain = 1.0
                if self.filter_time > 0.0:
                    gain = 1.0 - math.exp(-elapsed / self.filter_time)
                estimate = predicted.copy()
                estimate[:3] += gain * innovation
                if self.disturbance_time_constant > 0.0 and elapsed > 0.0:
                    heading = predicted[2]
                    lateral = (-math.sin(heading) * innovation[0]
                               + math.cos(heading) * innovation[1])
                    learnt = self.disturbance + (gain / self.disturbance_time_constant) * np.array(
                        [lateral, innovation[2]])
                    self.disturbance = np.clip(learnt, -self.DISTURBANCE_LIMITS,
                                               self.DISTURBANCE_LIMITS)
        if estimate is None:  # a start or a jump: the pose measured, the wheels predicted
            steering = self._steering
            if previous is not None and previous_time <= time <= previous_time + self.RESET_GAP_S:
                steering = float(self.propagate(previous, previous_time, time)[3])
            elif previous is not None:  # long since: the servo has reached the command
                steering = float(self._acting(time)[1])
            estimate = np.array([*measured, steering])
        self._prune(min(time, previous_time) if previous is not None else time)
        self._estimate, self._estimate_time = estimate, time
        return estimate

    def plan_state(self, time: float, measured: np.ndarray) -> tuple[float, np.ndarray]:
        """(time, state) to plan from: the estimate carried over the actuation delay."""
        estimate = self.estimate(time, measured)
        if self.delay <= 0.0:
            return time, estimate
        return time + self.delay, self.propagate(estimate, time, time + self.delay)
