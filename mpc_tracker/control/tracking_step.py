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
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from mpc_tracker.control.arrays import FloatArray, IntArray
from mpc_tracker.control.estimator import StateEstimator
from mpc_tracker.control.model import wrap_angle
from mpc_tracker.control.mpc import LtvMpc, MpcResult, MpcSettings
from mpc_tracker.control.path_progress import START, PathProgress
from mpc_tracker.control.reference import Reference, ReferenceHorizon
from mpc_tracker.control.speed_limit import NO_CAP, LowerCap, SpeedBound, SpeedCap
from mpc_tracker.control.speed_profile import ramp_elapsed

if TYPE_CHECKING:
    from mpc_tracker.control.reversing import SegmentedReference

TWIST_MODES = ("auto", "true", "false")  # use_measured_twist
# m/s: at a cusp the next segment starts once the rear axle is slower than this. The same
# level the control loop takes a measured twist as noise below; at it, a 0.6 s speed loop
# (the slow end of real cars) rolls on by 0.03 m, within the default cusp_tolerance.
CUSP_STOP_SPEED = 0.05
# s the rear axle must stay slower than CUSP_STOP_SPEED to be at rest: one wheel-speed sample
# 2 sigma off (0.04 m/s noise) read "stopped" with the car still rolling at 0.13-0.17 m/s,
# 9-10 cm short of the cusp (the family's held-out three-point turn, vehicle 2 sample 1).
CUSP_STOP_HOLD_S = 0.05
# s beyond the speed loop's 3 tau and the delay after which a car commanded to stand still is
# at rest whatever its wheel speed reads (a wheel speed biased by more than CUSP_STOP_SPEED
# held a car before its cusp for ever, and noise cancelled its wheels' turn at rest).
REST_SETTLE_S = 0.5

# rad: after a cusp the car moves once its wheels are this close to the new segment's first
# steering angle: a curvature error of 0.02 1/m on a 2.5 m wheelbase, 1 cm off over 1 m.
CUSP_STEERING_TOLERANCE = 0.05
STEERING_AT_CUSP = "steering_at_cusp"  # the status of a step that steers at rest
STEERING_AT_CUSP_MESSAGE = "at the cusp: steering to the next segment at rest"


def stops_since(stopped_since: float | None, time: float, speed: float) -> float | None:
    """When the run of stop commands began (s), a command of ``speed`` (m/s) sent at ``time``.

    A stop command is one slower than CUSP_STOP_SPEED; None after one that moves.
    """
    if abs(speed) >= CUSP_STOP_SPEED:
        return None
    return time if stopped_since is None else stopped_since


def settled_at_rest(stopped_since: float | None, time: float, speed_time_constant: float,
                    delay: float) -> bool:
    """Whether stop commands since ``stopped_since`` (s) have settled by ``time`` (s)."""
    return stopped_since is not None and (
        time - stopped_since >= 3.0 * speed_time_constant + delay + REST_SETTLE_S)


class CuspProcedure:
    """What happens at a cusp, for the MPC tracker and the baselines alike.

    Once a horizon says ``cusp`` and the rear axle has been slower than CUSP_STOP_SPEED for
    CUSP_STOP_HOLD_S, the next direction segment begins (:meth:`advance`). Then, still at
    rest, the wheels turn to the new segment's first steering angle (:meth:`steering_first`,
    as Autoware's keep_steer_control_until_converged): a slow servo turning while the car
    already moves steers the first metres the wrong way (a 0.4 rad/s servo on a three-point
    turn: reverse RMS 19.8 cm without, 0.9 mm with).
    """

    def __init__(self, reference: Reference | None = None) -> None:
        # After a cusp, and at the start of a path with cusps: steering at rest until the
        # wheels are at the segment's first angle. At the start because a car at rest
        # (odometry says nothing of its wheels, taken as straight) that turns its wheels
        # only while it moves off drives the first metres off a tight first arc (the nodes'
        # three-point turn: 31.9 mm RMS on its first leg, 0.09 mm offline where the wheels
        # start at the angle). Forward-only paths start as they always did.
        self.aligning = hasattr(reference, "segments")
        self._slow_since: float | None = None  # s: the first of the slow steps since
        self.resting = False  # at rest at the last step (see observe)

    def observe(self, time: float, speed: float) -> bool:
        """Whether the car is at rest (``speed``: the rear axle's, m/s, at ``time``, s).

        At rest: this speed and every one for CUSP_STOP_HOLD_S before it slower than
        CUSP_STOP_SPEED (NaN counts as moving).
        """
        if not abs(speed) < CUSP_STOP_SPEED:
            self._slow_since = None
        elif self._slow_since is None or time < self._slow_since:  # or the clock jumped back
            self._slow_since = time
        self.resting = (self._slow_since is not None
                        and time - self._slow_since >= CUSP_STOP_HOLD_S - 1e-6)
        return self.resting

    def advance(self, reference: Reference, horizon: ReferenceHorizon, speed: float,
                query: Callable[[PathProgress], ReferenceHorizon], time: float
                ) -> tuple[ReferenceHorizon, str]:
        """The horizon to drive on and what changed ("" if nothing).

        ``speed`` (m/s) is the rear axle's as known at ``time`` (s), every step (it makes
        :meth:`observe`'s verdict); ``query(progress)`` the horizon of the reference for
        another progress (the same time and state).
        """
        if not self.observe(time, speed) or not horizon.cusp:
            return horizon, ""
        # Only a SegmentedReference's horizons say cusp.
        horizon = query(cast("SegmentedReference", reference).next_segment(horizon.progress))
        self.aligning = True
        kind = "reverse" if horizon.direction < 0 else "forward"
        return horizon, f"cusp: now direction segment {horizon.progress.segment}, {kind}"

    def steering_first(self, horizon: ReferenceHorizon, steering: float, target: float
                       ) -> bool:
        """Whether to stay at rest turning the wheels (at ``steering``) to ``target`` (rad)."""
        if not self.aligning or horizon.warning or horizon.goal_reached or horizon.cusp:
            return False
        if abs(steering - target) > CUSP_STEERING_TOLERANCE:
            return True
        self.aligning = False
        return False


def segments_driven(reference: Reference, times: FloatArray, states: FloatArray,
                    speeds: FloatArray, steps: int, step_time: float) -> IntArray:
    """The direction segment (K,) a tracker that measured ``states`` (K, 3) tracked per step.

    The tracker's own decisions on the reference alone: each step's horizon from the
    progress the step before kept, moved on at a cusp by :meth:`CuspProcedure.advance` with
    the rear-axle ``speeds`` (K,) (m/s) known at each step. A recorded run's evaluation
    learns from this which way each command had to drive (from the path and the run's
    parameters, not from the command's sign). All zeros for a path without segments; a
    state that is not finite keeps the segment of the step before.
    """
    segments = np.zeros(len(times), dtype=int)
    if not hasattr(reference, "segments"):
        return segments
    procedure = CuspProcedure()
    progress = START
    for k, (time, state, speed) in enumerate(zip(times, states, speeds, strict=True)):
        state = np.asarray(state, dtype=float)[:3]
        if np.all(np.isfinite(state)):
            def query(other: PathProgress, time: float = float(time),
                      state: FloatArray = state) -> ReferenceHorizon:
                return reference.horizon(time, state, steps, step_time, other)

            horizon, _ = procedure.advance(reference, query(progress), float(speed), query,
                                           float(time))
            progress = horizon.progress
        segments[k] = progress.segment
    return segments


def steering_at_rest(command: FloatArray, target: float, rate_limit: float, elapsed: float
                     ) -> FloatArray:
    """[0, alpha]: the last ``command``'s steering moved to ``target`` within ``rate_limit``."""
    now = float(command[1])
    turn = rate_limit * elapsed
    return np.array([0.0, now + min(max(target - now, -turn), turn)])


@dataclass(frozen=True)
class TrackingStep:
    """What one control step decided and why."""

    time: float  # s
    command: FloatArray  # [v (m/s), alpha (rad)]
    mpc: MpcResult | None  # None when the reference said not to drive
    reference: ReferenceHorizon | None
    status: str  # an MpcStatus value, "goal_reached" or "reference_warning"
    message: str = ""
    plan_state: FloatArray | None = None  # (3,) the state the MPC planned from (estimate)
    wheel_speed_bias: float = 0.0  # m/s: the estimator's learnt wheel-speed bias at the step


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
                                        settings.actuated, settings.disturbance_time_constant,
                                        filter_distance=settings.measurement_filter_distance,
                                        filter_time_limit=settings.measurement_filter_time_limit,
                                        filter_noise=settings.measurement_filter_noise,
                                        heading_noise=settings.measurement_filter_heading_noise,
                                        turn_speed=settings.disturbance_turn_speed)
        self.previous_command: FloatArray | None = None
        self._previous_time: float | None = None
        self._stopped_since: float | None = None  # s: first of the stop commands since
        self.progress: PathProgress = START  # passed to each horizon, the answer's kept
        self.speed_cap: SpeedCap = NO_CAP  # the stack's speed limit over time (rear axle)
        self.cusp = CuspProcedure(reference)  # the stop and steering at rest at a cusp
        self.stop_cap: SpeedCap = NO_CAP  # the collision check's stop (rear axle), beside it

    def wheel_speed(self, measured: float) -> float:
        """The rear axle's speed (m/s) from the odometry's wheel speed ``measured`` (m/s).

        Less the wheel-speed bias the estimator learnt (0 until it dead-reckons on the twist).
        """
        return measured - float(self.estimator.twist_bias[0])

    @property
    def at_rest(self) -> bool:
        """Whether the last step found the car at rest, as a cusp's switch judges it."""
        return self.cusp.resting

    @property
    def use_measured_twist(self) -> bool:
        """Whether :meth:`step` wants the odometry's twist (``auto`` decides on what arrives)."""
        return self.twist_mode != "false"

    def _estimator_twist(self, twist: FloatArray | None) -> FloatArray | None:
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
        self.cusp = CuspProcedure(reference)
        self.mpc.reset()

    def continue_on(self, reference: Reference, time: float, speed: float,
                    keep_plan: bool, state: FloatArray | None = None) -> None:
        """Track a new version of the path (a planner's replan) without starting over.

        The robot is searched for on the new path; the speed ramp goes on from ``speed``
        (m/s, rear axle, negative reversing, measured at ``time`` s) instead of from rest;
        the previous plan stays the fallback when ``keep_plan`` (the new path agrees with
        it). On a path with cusps the direction segment is the one the antenna ``state``
        (3,) is on in its direction of motion (:meth:`_direction_of_motion`): segment
        indices of two versions of a path need not match (a planner re-sending a three-point
        turn with one more leg while the robot reverses must keep it reversing).
        """
        previous, self.reference = self.reference, reference
        direction = self._direction_of_motion(previous, speed)
        segment = 0
        choose = getattr(reference, "segment_to_continue", None)
        if choose is not None and state is not None and np.all(np.isfinite(state[:2])):
            segment = int(choose(np.asarray(state, dtype=float), direction,
                                 self.progress.segment))
        directions = getattr(reference, "directions", (1,))
        ramp_start = None
        settings = getattr(reference, "settings", None)
        rate = getattr(settings, "path_acceleration_limit", None)
        # The ramp goes on when the robot already moves the way its segment drives.
        along = speed * directions[min(segment, len(directions) - 1)]
        if rate and along > 0.0 and math.isfinite(along) and math.isfinite(time):
            ramp_start = time - ramp_elapsed(along, rate,
                                             getattr(settings, "speed_time_constant", 0.0))
        self.progress = PathProgress(arc_m=None, time=None, ramp_start=ramp_start,
                                     segment=segment)
        if not keep_plan:
            self.mpc.reset()

    def _direction_of_motion(self, previous: Reference | None, speed: float) -> int:
        """+1 or -1: the sign of ``speed`` (m/s) when moving, else the tracked segment's way.

        At rest (slower than CUSP_STOP_SPEED, or at rest as the last step judged it, as at a
        cusp) the robot is about to drive the way its segment goes, not the way it came.
        """
        if not self.at_rest and math.isfinite(speed) and abs(speed) >= CUSP_STOP_SPEED:
            return 1 if speed > 0.0 else -1
        directions = getattr(previous, "directions", (1,))
        return int(directions[min(max(self.progress.segment, 0), len(directions) - 1)])

    def start_from(self, command: FloatArray | None) -> None:
        """Declare the input the vehicle applies now (rate limits start from it)."""
        self.previous_command = None if command is None else np.asarray(command, dtype=float)
        self._previous_time = None
        self._stopped_since = None
        self.mpc.reset()  # a plan from before (e.g. before a stop) must not be replayed
        self.estimator.reset(self.previous_command)

    def step(self, time: float, state: FloatArray, twist: FloatArray | None = None
             ) -> TrackingStep:
        """Command for the measured antenna ``state`` (3,) at ``time`` (s).

        ``twist``: the odometry's [wheel speed (m/s, rear axle), yaw rate (rad/s)], used by
        the estimator as ``use_measured_twist`` says (see :meth:`_estimator_twist`).
        """
        settings = self.settings
        reference = self.reference
        if reference is None:
            return self._hold(time, None, "reference_warning", "no reference to track")
        state = np.asarray(state, dtype=float)
        plan_time, plan_state = time, state
        measured_twist = None
        if state.shape == (3,) and np.all(np.isfinite(state)):
            measured_twist = self._estimator_twist(twist)
            plan_time, plan_state = self.estimator.plan_state(time, state, measured_twist)
        # The speed limit from the time the command acts (plan_time: after the delay).
        cap: SpeedBound = self.speed_cap
        if self.stop_cap is not NO_CAP:
            cap = LowerCap(self.speed_cap, self.stop_cap)
        bounds = cap.bounds(plan_time, settings.horizon_steps, settings.step_time,
                            settings.speed_limit)
        horizon = reference.horizon(
            plan_time, plan_state[:3], settings.horizon_steps, settings.step_time, self.progress,
            None if bounds is None else cap,
        )
        speed_now = self._speed_now(time, plan_state, measured_twist)
        moving = min(abs(speed_now), abs(float(self._commanded()[0])))
        if self.cusp.aligning and moving >= CUSP_STOP_SPEED:
            # A path that came while moving (measured and commanded): no steering at rest.
            # Not the wheel speed alone: its noise or bias at rest cancelled the turn.
            self.cusp.aligning = False
        horizon, switched = self.cusp.advance(
            reference, horizon, speed_now,
            lambda progress: reference.horizon(plan_time, plan_state[:3],
                                                    settings.horizon_steps,
                                                    settings.step_time, progress,
                                                    None if bounds is None else cap),
            time)
        if switched:
            self.mpc.reset()
        self.progress = horizon.progress
        target = float(horizon.inputs[0, 1]) if self.cusp.aligning else 0.0
        if self.cusp.aligning and self.cusp.steering_first(
                horizon, self._steering_now(plan_state), target):
            self.progress = replace(self.progress, ramp_start=None)  # the ramp waits
            since_previous = (settings.step_time if self._previous_time is None
                              else max(time - self._previous_time, 0.0))
            self.mpc.reset()
            command = steering_at_rest(self._commanded(), target,
                                       settings.steering_rate_limit, since_previous)
            return self._commit(time, command, None, horizon, STEERING_AT_CUSP,
                                switched or STEERING_AT_CUSP_MESSAGE)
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
                if horizon.direction < 0:
                    # The disturbance grows with the lateral acceleration: at each step's own
                    # speed, so it fades where the reference stops. Held at the plan state's
                    # over a stop (a reverse S ending on its arc at 2 m/s), the reference's
                    # heading turned by atan(d_y / v) as v -> 0 and the car stopped 42-95 mrad
                    # off the goal's heading. Forward segments still hold it (their runs
                    # unchanged).
                    disturbance = self.estimator.disturbance_along(horizon.inputs[:, 0],
                                                                   horizon.inputs[:, 1])
        self.mpc.set_direction(horizon.direction)
        result = self.mpc.solve(
            plan_state, horizon.states, horizon.inputs, self.previous_command, elapsed,
            disturbance, bounds,
        )
        return self._commit(time, result.command, result, horizon, result.status.value,
                            result.message or switched, plan_state[:3])

    def _steering_now(self, plan_state: FloatArray) -> float:
        """The wheels' angle (rad): the actuated model's estimate, else the last command."""
        if plan_state.ndim == 1 and len(plan_state) >= 4:
            return float(plan_state[3])
        return float(self._commanded()[1])

    def _speed_now(self, time: float, plan_state: FloatArray, twist: FloatArray | None
                   ) -> float:
        """The rear-axle speed (m/s) as known now: measured, else modelled, else commanded.

        The odometry's wheel speed less the estimator's learnt wheel-speed bias when the
        tracker takes it, but zero once the stop commands (slower than CUSP_STOP_SPEED) have
        lasted long enough for the speed loop to settle (:func:`settled_at_rest`); else the
        speed-loop state of the actuated model; else the last command (exact with an ideal
        speed loop). The bias out because a wheel speed biased by 0.15 m/s toward the cusp read
        "stopped" with the car still rolling at 0.2 m/s, 10 cm short of the cusp (the tight
        gap's two missed cusps on the plant family). All come from the odometry and the
        commands, so replay-check decides a cusp the same way; a bag's evaluation
        (``evaluation._known_speeds``) takes the bias each step reported.
        """
        if twist is not None:
            actuated = self.settings.actuated
            lag = 0.0 if actuated is None else actuated.speed_time_constant
            if settled_at_rest(self._stopped_since, time, lag, self.estimator.delay):
                return 0.0
            return self.wheel_speed(float(twist[0]))
        if plan_state.shape == (5,):
            return float(plan_state[4])
        return float(self._commanded()[0])

    def _commanded(self) -> FloatArray:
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
        command: FloatArray,
        result: MpcResult | None,
        horizon: ReferenceHorizon | None,
        status: str,
        message: str,
        plan_state: FloatArray | None = None,
    ) -> TrackingStep:
        self.previous_command = command
        self._previous_time = time
        self._stopped_since = stops_since(self._stopped_since, time, float(command[0]))
        self.estimator.record(time, command)
        return TrackingStep(time, command, result, horizon, status, message, plan_state,
                            float(self.estimator.twist_bias[0]))


def step_values(step: TrackingStep, state: FloatArray, fallback_count: int) -> dict[str, Any]:
    """What a step reports in diagnostics: command, solver health, tracking errors, progress.

    The controller node and the offline run's bag report the same keys through this.
    """
    result, horizon = step.mpc, step.reference
    values: dict[str, Any] = {
        "fallback_count": fallback_count,
        "status": step.status,
        "speed_mps": float(step.command[0]),
        "steering_angle_rad": float(step.command[1]),
        # what a bag's evaluation takes out of the wheel speed to find the cusps switched
        "wheel_speed_bias_mps": step.wheel_speed_bias,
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
