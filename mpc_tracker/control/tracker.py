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
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import wrap_angle
from mpc_tracker.control.mpc import LtvMpc, MpcResult, MpcSettings
from mpc_tracker.control.path_progress import START, PathProgress
from mpc_tracker.control.reference import Reference, ReferenceHorizon
from mpc_tracker.control.speed_limit import NO_CAP, LowerCap, SpeedCap

TWIST_MODES = ("auto", "true", "false")  # use_measured_twist


@dataclass(frozen=True)
class TrackingStep:
    """What one control step decided and why."""

    time: float  # s
    command: np.ndarray  # [v (m/s), alpha (rad)]
    mpc: MpcResult | None  # None when the reference said not to drive
    reference: ReferenceHorizon | None
    status: str  # an MpcStatus value, "goal_reached" or "reference_warning"
    message: str = ""
    plan_state: np.ndarray | None = None  # (3,) the state the MPC planned from (estimate)


class MpcTracker:
    """An LTV-MPC following a :class:`~mpc_tracker.control.reference.Reference`.

    ``delay_compensation`` (s) is the known delay from command to wheels and
    ``measurement_filter_time`` (s) the time constant of the GPS filter (0: none); see
    :class:`StateEstimator`.

    The tracker keeps the reference's :attr:`progress` along the path (the reference itself
    is a pure query): a new reference starts from :data:`START`; a restart after a stop
    (:meth:`start_from`) keeps it, so the robot is searched for where it stopped. It also
    keeps the stack's :attr:`speed_cap`, which bounds the reference's speed and the MPC's
    planned speeds (set by the control loop; no new path or restart lifts it), and the
    collision check's :attr:`stop_cap`, which bounds them as well.
    """

    def __init__(
        self,
        settings: MpcSettings,
        reference: Reference | None = None,
        delay_compensation: float = 0.0,
        measurement_filter_time: float = 0.0,
        use_measured_twist: str = "auto",
    ) -> None:
        self.settings = settings
        if use_measured_twist not in TWIST_MODES:
            raise ValueError(f"use_measured_twist {use_measured_twist!r} is not one of "
                             f"{', '.join(TWIST_MODES)}")
        self.twist_mode = use_measured_twist
        self.twist_seen = False  # auto: whether a non-zero twist has arrived (it carries one)
        self.mpc = LtvMpc(settings)
        self.reference = reference
        self.estimator = StateEstimator(settings.geometry, settings.step_time,
                                        delay_compensation, measurement_filter_time,
                                        settings.actuated, settings.disturbance_time_constant)
        self.previous_command: np.ndarray | None = None
        self._previous_time: float | None = None
        self.progress: PathProgress = START  # passed to each horizon, the answer's kept
        self.speed_cap: SpeedCap = NO_CAP  # the stack's speed limit over time (rear axle)
        self.stop_cap: SpeedCap = NO_CAP  # the collision check's stop (rear axle), beside it

    @property
    def use_measured_twist(self) -> bool:
        """Whether :meth:`step` wants the odometry's twist (``auto`` decides on what arrives)."""
        return self.twist_mode != "false"

    def _estimator_twist(self, twist: np.ndarray | None) -> np.ndarray | None:
        """The twist the estimator may use: ``auto`` takes it once a non-zero one arrived.

        Odometry without a twist (a GPS receiver's pose alone) fills it with zeros; dead
        reckoning on those would hold the pose still while the car moves. A twist of all
        zeros is real only at a standstill, where the commands say the same.
        """
        if twist is None or self.twist_mode == "false":
            return None
        if self.twist_mode == "auto" and not self.twist_seen:
            if not (twist[0] or twist[1]):
                return None
            self.twist_seen = True
        return twist

    @property
    def delay_compensation(self) -> float:
        """Known actuation delay (s) the plan compensates."""
        return self.estimator.delay

    def set_reference(self, reference: Reference | None) -> None:
        """Track a new reference from the next step on, from no progress along it."""
        self.reference = reference
        self.progress = START
        self.mpc.reset()

    def continue_on(self, reference: Reference, time: float, speed: float,
                    keep_plan: bool) -> None:
        """Track a new version of the path (a planner's replan) without starting over.

        The robot is searched for on the new path; the speed ramp goes on from ``speed``
        (m/s, measured at ``time`` s) instead of from rest; the previous plan stays the
        fallback when ``keep_plan`` (the new path agrees with it).
        """
        self.reference = reference
        ramp_start = None
        rate = getattr(getattr(reference, "settings", None), "path_acceleration_limit", None)
        if rate and speed > 0.0 and math.isfinite(speed) and math.isfinite(time):
            ramp_start = time - speed / rate
        self.progress = PathProgress(arc_m=None, time=None, ramp_start=ramp_start)
        if not keep_plan:
            self.mpc.reset()

    def start_from(self, command: np.ndarray | None) -> None:
        """Declare the input the vehicle applies now (rate limits start from it)."""
        self.previous_command = None if command is None else np.asarray(command, dtype=float)
        self._previous_time = None
        self.mpc.reset()  # a plan from before (e.g. before a stop) must not be replayed
        self.estimator.reset(self.previous_command)

    def step(self, time: float, state: np.ndarray, twist: np.ndarray | None = None
             ) -> TrackingStep:
        """Command for the measured antenna ``state`` (3,) at ``time`` (s).

        ``twist``: the odometry's [wheel speed (m/s, rear axle), yaw rate (rad/s)], used by
        the estimator as ``use_measured_twist`` says (see :meth:`_estimator_twist`).
        """
        settings = self.settings
        if self.reference is None:
            return self._hold(time, None, "reference_warning", "no reference to track")
        state = np.asarray(state, dtype=float)
        plan_time, plan_state = time, state
        if state.shape == (3,) and np.all(np.isfinite(state)):
            plan_time, plan_state = self.estimator.plan_state(
                time, state, self._estimator_twist(twist))
        # The speed limit from the time the command acts (plan_time: after the delay).
        cap: SpeedCap | LowerCap = self.speed_cap
        if self.stop_cap is not NO_CAP:
            cap = LowerCap(self.speed_cap, self.stop_cap)
        bounds = cap.bounds(plan_time, settings.horizon_steps, settings.step_time,
                            settings.speed_limit)
        horizon = self.reference.horizon(
            plan_time, plan_state[:3], settings.horizon_steps, settings.step_time, self.progress,
            None if bounds is None else cap,  # type: ignore[arg-type]
        )
        self.progress = horizon.progress
        if horizon.warning:
            return self._hold(time, horizon, "reference_warning", horizon.warning)
        if horizon.goal_reached:
            return self._hold(time, horizon, "goal_reached", "goal reached")
        elapsed = None if self._previous_time is None else time - self._previous_time
        disturbance = None
        if settings.actuated is not None:
            if plan_state.shape == (3,):  # a state the estimator refused: wheels unknown
                speed, steering = self._commanded()  # taken to be where they were told
                plan_state = np.append(plan_state, [steering, speed][
                    : settings.actuated.state_size - 3])
            if settings.disturbance_time_constant > 0.0:
                disturbance = self.estimator.disturbance
        result = self.mpc.solve(
            plan_state, horizon.states, horizon.inputs, self.previous_command, elapsed,
            disturbance, bounds,
        )
        return self._commit(time, result.command, result, horizon, result.status.value,
                            result.message, plan_state[:3])

    def _commanded(self) -> np.ndarray:
        """The last command [v, alpha], zero before any."""
        return np.zeros(2) if self.previous_command is None else self.previous_command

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
        plan_state: np.ndarray | None = None,
    ) -> TrackingStep:
        self.previous_command = command
        self._previous_time = time
        self.estimator.record(time, command)
        return TrackingStep(time, command, result, horizon, status, message, plan_state)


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
