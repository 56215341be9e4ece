# SPDX-License-Identifier: Apache-2.0
"""The tracking loop's one step: measured state and time in, command out.

Shared by the offline simulation and the controller node, so both make the same decisions:
ask the reference for a horizon, refuse to drive when it raises a warning, otherwise solve
the MPC with the last command as the start of the rate limits.

Actuation delay: a command reaches the wheels ``delay_compensation`` seconds after it is
sent, so the commands sent in the last ``delay`` seconds will act before this one does. The
tracker keeps them, propagates the measured (optionally filtered) state through them (RK4 of
the same model) and plans from the predicted state at ``time + delay``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.model import VehicleGeometry, rk4_step, wrap_angle
from mpc_tracker.mpc import LtvMpc, MpcResult, MpcSettings
from mpc_tracker.reference import Reference, ReferenceHorizon


@dataclass(frozen=True)
class TrackingStep:
    """What one control step decided and why."""

    time: float  # s
    command: np.ndarray  # [v (m/s), alpha (rad)]
    mpc: MpcResult | None  # None when the reference said not to drive
    reference: ReferenceHorizon | None
    status: str  # an MpcStatus value, "goal_reached" or "reference_warning"
    message: str = ""


class StateEstimator:
    """What the vehicle will be doing when the next command acts, from GPS and commands sent.

    Keeps the commands sent with their times. A command sent at ``t_i`` acts from
    ``t_i + delay`` until the next one does (before any, the ``reset`` input or standstill).
    :meth:`propagate` integrates the model (RK4, steps of at most ``step_time``) through
    them. With ``filter_time`` > 0 each measurement is blended with the state predicted
    from the previous estimate, ``x = x_pred + (1 - exp(-dt / filter_time)) (z - x_pred)``:
    GPS noise is averaged over about ``filter_time`` seconds while the model carries the
    motion, so the estimate does not lag. A measurement more than ``RESET_DISTANCE_M`` or
    ``RESET_HEADING`` from the prediction (a jump, a new start) replaces the estimate.
    """

    RESET_DISTANCE_M = 1.0
    RESET_HEADING = 0.5  # rad

    def __init__(
        self, geometry: VehicleGeometry, step_time: float, delay: float = 0.0,
        filter_time: float = 0.0,
    ) -> None:
        self.geometry = geometry
        self.step_time = step_time
        self.delay = max(float(delay), 0.0)  # s
        self.filter_time = max(float(filter_time), 0.0)  # s
        self._sent: deque[tuple[float, np.ndarray]] = deque()  # (time sent, command)
        self._estimate: np.ndarray | None = None
        self._estimate_time = 0.0

    def reset(self, command: np.ndarray | None = None) -> None:
        """Forget commands and estimate; ``command`` is the input acting now, if known."""
        self._sent.clear()
        if command is not None:
            self._sent.append((-math.inf, np.asarray(command, dtype=float)))
        self._estimate = None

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

    def _prune(self, time: float) -> None:
        """Drop commands that stopped acting before ``time``."""
        sent = self._sent
        while len(sent) > 1 and sent[1][0] + self.delay <= time + 1e-9:
            sent.popleft()

    def estimate(self, time: float, measured: np.ndarray) -> np.ndarray:
        """Filtered antenna state at ``time`` (the measurement itself without filtering)."""
        measured = np.asarray(measured, dtype=float)
        previous, previous_time = self._estimate, self._estimate_time
        estimate = measured
        if self.filter_time > 0.0 and previous is not None and time >= previous_time:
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

    def plan_state(self, time: float, measured: np.ndarray) -> tuple[float, np.ndarray]:
        """(time, state) to plan from: the estimate carried over the actuation delay."""
        estimate = self.estimate(time, measured)
        if self.delay <= 0.0:
            return time, estimate
        return time + self.delay, self.propagate(estimate, time, time + self.delay)


class MpcTracker:
    """An LTV-MPC following a :class:`~mpc_tracker.reference.Reference`.

    ``delay_compensation`` (s) is the known delay from command to wheels and
    ``measurement_filter_time`` (s) the time constant of the GPS filter (0: none); see
    :class:`StateEstimator`.
    """

    def __init__(
        self,
        settings: MpcSettings,
        reference: Reference | None = None,
        delay_compensation: float = 0.0,
        measurement_filter_time: float = 0.0,
    ) -> None:
        self.settings = settings
        self.mpc = LtvMpc(settings)
        self.reference = reference
        self.estimator = StateEstimator(settings.geometry, settings.step_time,
                                        delay_compensation, measurement_filter_time)
        self.previous_command: np.ndarray | None = None
        self._previous_time: float | None = None

    @property
    def delay_compensation(self) -> float:
        """Known actuation delay (s) the plan compensates."""
        return self.estimator.delay

    def set_reference(self, reference: Reference | None) -> None:
        """Track a new reference from the next step on."""
        self.reference = reference
        self.mpc.reset()

    def start_from(self, command: np.ndarray | None) -> None:
        """Declare the input the vehicle applies now (rate limits start from it)."""
        self.previous_command = None if command is None else np.asarray(command, dtype=float)
        self._previous_time = None
        self.mpc.reset()  # a plan from before (e.g. before a stop) must not be replayed
        self.estimator.reset(self.previous_command)

    def step(self, time: float, state: np.ndarray) -> TrackingStep:
        """Command for the measured antenna ``state`` (3,) at ``time`` (s)."""
        settings = self.settings
        if self.reference is None:
            return self._hold(time, None, "reference_warning", "no reference to track")
        state = np.asarray(state, dtype=float)
        plan_time, plan_state = time, state
        if state.shape == (3,) and np.all(np.isfinite(state)):
            plan_time, plan_state = self.estimator.plan_state(time, state)
        horizon = self.reference.horizon(
            plan_time, plan_state, settings.horizon_steps, settings.step_time
        )
        if horizon.warning:
            return self._hold(time, horizon, "reference_warning", horizon.warning)
        if horizon.goal_reached:
            return self._hold(time, horizon, "goal_reached", "goal reached")
        elapsed = None if self._previous_time is None else time - self._previous_time
        result = self.mpc.solve(
            plan_state, horizon.states, horizon.inputs, self.previous_command, elapsed
        )
        return self._commit(time, result.command, result, horizon, result.status.value,
                            result.message)

    def _hold(
        self, time: float, horizon: ReferenceHorizon | None, status: str, message: str
    ) -> TrackingStep:
        """Stop: zero speed, steering where it is."""
        steering = 0.0 if self.previous_command is None else float(self.previous_command[1])
        self.mpc.reset()
        return self._commit(time, np.array([0.0, steering]), None, horizon, status, message)

    def _commit(
        self,
        time: float,
        command: np.ndarray,
        result: MpcResult | None,
        horizon: ReferenceHorizon | None,
        status: str,
        message: str,
    ) -> TrackingStep:
        self.previous_command = command
        self._previous_time = time
        self.estimator.record(time, command)
        return TrackingStep(time, command, result, horizon, status, message)


def step_values(step: TrackingStep, state: np.ndarray, fallback_count: int) -> dict[str, Any]:
    """What a step reports in diagnostics: command, solver health, tracking errors, progress.

    The controller node and the offline run's bag report the same keys through this.
    """
    result, horizon = step.mpc, step.reference
    values: dict[str, Any] = {
        "fallback_count": fallback_count,
        "status": step.status,
        "speed_mps": float(step.command[0]),
        "steering_angle_rad": float(step.command[1]),
    }
    if result is not None:
        values.update(
            solver_status=result.solver_status,
            iterations=result.iterations,
            solve_time_ms=1e3 * result.solve_time_s,
            compute_time_ms=1e3 * result.compute_time_s,
        )
    if horizon is not None:
        ref = horizon.states[0]
        dx, dy = state[0] - ref[0], state[1] - ref[1]
        values.update(
            cross_track_error_m=-math.sin(ref[2]) * dx + math.cos(ref[2]) * dy,
            heading_error_rad=float(wrap_angle(state[2] - ref[2])),
            progress_m=horizon.progress_m,
        )
    return values
