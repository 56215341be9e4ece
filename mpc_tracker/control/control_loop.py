# SPDX-License-Identifier: Apache-2.0
"""The controller's per-message decisions, without ROS: what to send for each input.

One class owns every decision the controller makes about a message, so the controller node,
replay-check and the offline equivalence tests cannot disagree:

- no command before a path has arrived;
- a stop (speed 0, steering held) for odometry with NaN/Inf, older than ``odom_timeout``,
  unreadable, in another frame than the path, or while the path is refused; the rate limits
  then restart from standstill;
- the first accepted odometry starts the rate limits from the vehicle's measured motion,
  with steering 0 below :data:`START_SPEED` (the yaw rate of a slow twist is noise);
- the same odometry re-sent (lockstep start) gets the same answer; a frozen sensor repeating
  an old fix falls through to the age check and gets a stop;
- the watchdog stops a moving robot once no odometry came for ``odom_timeout``;
- a parameter change rebuilds the tracker from the last command, and the path with it only
  when it changes what the path's reference is built from (:func:`path_rebuild_needed`);
- odometry whose child frame is not the configured point's (``odometry_point``: the antenna's
  ``antenna_frame`` or the rear axle's ``base_frame``) gets a stop; base_link odometry is moved
  to the antenna before tracking;
- a halt (a cancelled FollowPath goal) stops the robot until a new path arrives (or a goal
  sends the tracked one again);
- a replan continues from the newest measured speed, also when the odometry before it only
  got stops (a halt, a refused path);
- a speed limit of the stack (Nav2's SpeedLimit: percent of ``speed_limit`` or m/s, 0 none)
  bounds the reference and the MPC from the next step, ramped at the path's deceleration and
  acceleration (:mod:`~mpc_tracker.control.speed_limit`); one that means nothing is refused
  and the previous limit holds;
- with ``use_costmap``, the MPC's planned footprints are checked against the costmap each
  step (:mod:`~mpc_tracker.control.collision`); an obstacle on the plan brakes the car to
  stop before it from the next step (a stop cap beside the speed limit's), held while that
  pose stays blocked; a path blocked for ``collision_timeout`` ends a FollowPath goal
  (NO_VALID_CONTROL); no costmap, one older than ``costmap_timeout``, or one in another frame
  than the path's without a transform on /tf fresher than ``transform_timeout`` is a stop,
  and one that lasts ``collision_timeout`` ends a goal (CONTROLLER_TIMED_OUT, TF_ERROR);
  a costmap that describes none is refused and the previous holds;
- where a FollowPath goal stands after each decision (:meth:`ControlLoop.goal_report`): from
  :meth:`ControlLoop.goal_started` until the goal's own path is swapped in, nothing decided on
  another path (nor the silence of the odometry) is that goal's outcome;
- Nav2's goal and progress checks (:mod:`~mpc_tracker.control.goal_checks`): where the
  path's stop condition holds (``goal_tolerance`` along it), the goal is reached only with
  the antenna within ``xy_goal_tolerance`` of the last pose and the vehicle's heading within
  ``yaw_goal_tolerance`` of its orientation; a robot stopped there outside them is reported
  (a FollowPath goal: NO_VALID_CONTROL). A robot that the path asks to move and that has not
  moved ``required_movement_radius`` in ``movement_time_allowance`` (odometry stamps) is
  stopped until a new path (FAILED_TO_MAKE_PROGRESS).

Times are seconds on the caller's clock: the node's (sim time under ``use_sim_time``) or,
offline, the odometry stamps.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.collision import (
    Costmap,
    CostmapError,
    colliding_poses,
    footprint_polygon,
    path_lengths,
    remaining_distance,
    stop_cap,
)
from mpc_tracker.control.frame_tree import IDENTITY, FrameError, FrameTree
from mpc_tracker.control.goal_checks import GoalChecker, ProgressChecker
from mpc_tracker.control.mpc import MpcSettings, MpcStatus
from mpc_tracker.control.reference import PathError, PathSettings, Reference, path_reference
from mpc_tracker.control.speed_limit import NO_CAP, SpeedCap, SpeedLimitError, limit_speed
from mpc_tracker.control.tracking_step import (
    STEERING_AT_CUSP,
    MpcTracker,
    TrackingStep,
    step_values,
)
from mpc_tracker.control.vehicle_frame import antenna_motion, antenna_of_base
from mpc_tracker.params import with_defaults

if TYPE_CHECKING:  # step_record reads Fix from here: imported where a record is made
    from mpc_tracker.control.step_record import StepRecord

# m/s: below it a measured twist is noise, so a start takes the steering as 0, not atan(wL/v).
START_SPEED = 0.05

def format_numbers(values: Iterable[float]) -> str:
    """Numbers for a message to a person: a few significant digits each."""
    return "[" + ", ".join(f"{float(v):.4g}" for v in values) + "]"


# Diagnostic level of each tracking status.
STATUS_LEVELS = {
    MpcStatus.SOLVED.value: "ok",
    MpcStatus.SOLVED_INACCURATE.value: "warn",
    MpcStatus.FALLBACK_SHIFTED.value: "warn",
    MpcStatus.FALLBACK_STOP.value: "error",
    MpcStatus.INVALID_INPUT.value: "error",
    "reference_warning": "warn",
    "goal_reached": "ok",
    STEERING_AT_CUSP: "ok",
}


@dataclass(frozen=True)
class Fix:
    """One odometry of the antenna point, as the loop reads it."""

    stamp_ns: int  # header stamp (ns)
    frame_id: str  # frame of the pose
    child_frame_id: str  # frame of the twist
    state: FloatArray  # (3,) [x (m), y (m), phi (rad)]; NaN/Inf as received
    twist: tuple[float, float, float]  # (linear.x, linear.y (m/s), angular.z (rad/s))

    @property
    def time(self) -> float:
        """The stamp in seconds (sec + 1e-9 nanosec, as a message's stamp reads)."""
        seconds, nanoseconds = divmod(self.stamp_ns, 1_000_000_000)
        return seconds + 1e-9 * nanoseconds

    @property
    def key(self) -> FixKey:
        """What makes a re-sent odometry the same message."""
        return (self.stamp_ns, self.frame_id, float(self.state[0]), float(self.state[1]))


# A fix's stamp (ns), frame and position (m): what makes a re-sent odometry the same message.
FixKey = tuple[int, str, float, float]


@dataclass(frozen=True)
class Decision:
    """What to do about one input: the command to send (or none) and what to report."""

    command: FloatArray | None  # [v (m/s), alpha (rad)]; None: send nothing
    level: str  # "ok", "warn" or "error"
    message: str
    values: dict[str, Any] = field(default_factory=dict)  # diagnostics key/values
    reason: str = ""  # kind of the problem, for throttled logs ("" when all is well)
    step: TrackingStep | None = None  # the tracker's step, when one was taken
    repeated: bool = False  # the answer to an odometry already answered
    # Planned rates of the command: steering angle (rad/s), speed (m/s^2, m/s^3); zero for a
    # stop (AckermannDrive reads 0 as "as fast as possible").
    rates: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def stopped(self) -> bool:
        """Whether this is a stop decided by the loop (not by the tracker)."""
        return self.command is not None and self.step is None and not self.repeated


class StepDecision(Decision):
    """The decision of a tracker step: its diagnostics values and planned rates on first read.

    The twist command needs neither, so the node reads them after it is out (about 35 us of
    the callback after the 20 ms wait between messages).
    """

    step: TrackingStep  # always one here
    # (state, fallback count, step time (s), extra values): what values and rates are read from
    _reported: tuple[FloatArray, int, float, dict[str, Any] | None]

    def __init__(self, command: FloatArray, level: str, message: str, reason: str,
                 step: TrackingStep, state: FloatArray, fallback_count: int, step_time: float,
                 extra: dict[str, Any] | None = None) -> None:
        for name, value in (("command", command), ("level", level), ("message", message),
                            ("reason", reason), ("step", step), ("repeated", False),
                            ("_reported", (state, fallback_count, step_time, extra))):
            object.__setattr__(self, name, value)

    @property
    def reported(self) -> tuple[FloatArray, int, float, dict[str, Any] | None]:
        """(state, fallback count, step time (s), extra values): what values are read from."""
        return self._reported

    @functools.cached_property
    def values(self) -> dict[str, Any]:
        """The step's diagnostics key/values (see tracker.step_values), the collision check's."""
        state, fallback_count, _, extra = self._reported
        return {**step_values(self.step, state, fallback_count), **(extra or {})}

    @functools.cached_property
    def rates(self) -> tuple[float, float, float]:
        """The plan's rates of the command; zero for a fallback or no MPC step."""
        mpc = self.step.mpc
        if mpc is None or mpc.status.is_fallback:
            return (0.0, 0.0, 0.0)
        return planned_rates(mpc.predicted_inputs, self._reported[2])


@dataclass(frozen=True)
class PathOutcome:
    """Whether a path became the reference, and why not."""

    accepted: bool
    message: str
    changed: bool = True  # False: the same path again (a planner re-sending it)


@dataclass(frozen=True)
class LimitOutcome:
    """Whether a speed limit was taken, and what it does (or why it was refused)."""

    accepted: bool
    message: str
    record: StepRecord | None = None  # the step record of a limit taken, for ~/steps


@dataclass(frozen=True)
class CostmapOutcome:
    """Whether a costmap was taken, and what it holds (or why it was refused)."""

    accepted: bool
    message: str


@dataclass(frozen=True)
class Blocked:
    """The plan's pose an obstacle blocks (rear axle, costmap frame) and since when (s)."""

    pose: FloatArray  # (3,) [x (m), y (m), yaw (rad)]
    since: float


@dataclass(frozen=True)
class PlanCheck:
    """What the collision check of one plan adds to its step's decision."""

    level: str
    message: str
    reason: str
    values: dict[str, Any]


@dataclass(frozen=True)
class PreparedPath:
    """A path message's reference, built (possibly off the control thread) before it is used.

    ``reference`` is None when the path was refused, with ``problem`` saying why.
    """

    poses: FloatArray  # (K, 3)
    stamps: FloatArray | None  # (K,) s
    frame_id: str
    reference: Reference | None
    problem: str = ""
    stamp_ns: int = 0  # header stamp of the path message (ns): names it in step records

    def same_path(self, poses: FloatArray, stamps: FloatArray | None, frame_id: str) -> bool:
        """Whether ``poses``, ``stamps`` and ``frame_id`` are this path's (NaN equal to NaN)."""
        if frame_id != self.frame_id or poses.shape != self.poses.shape:
            return False
        if (stamps is None) != (self.stamps is None):
            return False
        return bool(np.array_equal(poses, self.poses, equal_nan=True)
                    and (stamps is None or self.stamps is None
                         or np.array_equal(stamps, self.stamps)))


def prepare_path(poses: FloatArray, stamps: FloatArray | None, frame_id: str,
                 values: Mapping[str, Any], stamp_ns: int = 0) -> PreparedPath:
    """Build the reference of a path (pure: safe to call on a worker thread)."""
    poses = np.asarray(poses, dtype=float)
    try:
        return PreparedPath(poses, stamps, frame_id, path_reference(poses, stamps, values),
                            stamp_ns=stamp_ns)
    except PathError as error:
        return PreparedPath(poses, stamps, frame_id, None, str(error), stamp_ns)


def build_unless_tracked(poses: FloatArray, stamps: FloatArray | None, frame_id: str,
                         stamp_ns: int, values: Mapping[str, Any],
                         tracked: PreparedPath | None) -> PreparedPath | None:
    """The path built with ``values``; None when it re-sends ``tracked`` (nothing to rebuild).

    The one rule of every way a path comes in: :meth:`ControlLoop.receive_path`, the node's
    worker and :class:`~mpc_tracker.control.path_updates.ImmediateBuilds`. A rebuild for new
    values passes ``tracked`` None.
    """
    if tracked is not None and tracked.same_path(poses, stamps, frame_id):
        return None
    return prepare_path(poses, stamps, frame_id, values, stamp_ns)


def path_rebuild_needed(old: Mapping[str, Any], new: Mapping[str, Any]) -> bool:
    """Whether a path's reference built with ``old`` values differs from one built with ``new``.

    :func:`prepare_path` reads the values only through :class:`PathSettings` (speeds and
    limits of the profile, resolution, smoothing, the vehicle's geometry, the size limits):
    its equality is the one list of the parameters a path depends on. MPC weights, the
    horizon, solver and timeout settings change the tracker only.
    """
    return PathSettings.from_parameters(old) != PathSettings.from_parameters(new)


# s: float seconds of stamps lose digits (49.6 - 49.5 is 0.10000000000000142), so an
# odometry exactly odom_future_tolerance ahead (a sim /clock one lockstep step behind the
# odometry it precedes, with the default tolerance and step of 0.1 s) is not refused.
STAMP_ROUNDING = 1e-6
# m: a new path within this of the previous horizon's reference states keeps the MPC's plan.
PLAN_AGREEMENT_M = 0.05
# m: a new path within this of the pose an obstacle blocks is the same route through it.
SAME_ROUTE_M = 0.2

# Outcomes of a FollowPath goal: "succeeded", or the name of a nav2_msgs FollowPath result
# error code (the node looks the number up in the message class).
SUCCEEDED = "succeeded"
GOAL_ERRORS = {
    "frame": "TF_ERROR",
    "child_frame": "TF_ERROR",
    "path": "INVALID_PATH",
    "stale": "CONTROLLER_TIMED_OUT",
    "silence": "CONTROLLER_TIMED_OUT",
    "blocked": "NO_VALID_CONTROL",
    # No fresh costmap (as Nav2's controller_server's "Costmap timed out waiting for update"),
    # or none placeable under the plan, for collision_timeout.
    "costmap_lost": "CONTROLLER_TIMED_OUT",
    "costmap_tf": "TF_ERROR",
    # Stopped at the end outside the goal tolerances: no command gets a car there from rest.
    "goal_missed": "NO_VALID_CONTROL",
    "progress": "FAILED_TO_MAKE_PROGRESS",
}
# A costmap refusal that lasted collision_timeout: the reason that ends a goal (GOAL_ERRORS).
LASTING_COSTMAP_REFUSALS = {"costmap": "costmap_lost", "costmap_frames": "costmap_tf"}


@dataclass(frozen=True)
class GoalReport:
    """Where a FollowPath goal stands after one decision: feedback, and its end if it ended."""

    distance_to_goal: float  # m along the path still to go (NaN: unknown)
    speed: float  # m/s, measured rear-axle speed
    outcome: str = ""  # "": still running; SUCCEEDED; or a FollowPath error code name
    message: str = ""


def planned_rates(inputs: FloatArray, step_time: float) -> tuple[float, float, float]:
    """(|d alpha/dt|, |dv/dt|, |d2v/dt2|) of a plan's first inputs ``(N, 2)`` [v, alpha].

    Differences of the first two (and three) planned inputs over ``step_time``; 0 where the
    plan is too short or not finite.
    """
    inputs = np.asarray(inputs, dtype=float)
    if inputs.ndim != 2 or len(inputs) < 2 or not np.all(np.isfinite(inputs[:3])):
        return (0.0, 0.0, 0.0)
    first = (inputs[1] - inputs[0]) / step_time
    jerk = 0.0
    if len(inputs) >= 3:
        jerk = abs(float(inputs[2, 0] - 2.0 * inputs[1, 0] + inputs[0, 0])) / step_time**2
    return (abs(float(first[1])), abs(float(first[0])), jerk)


class ControlLoop:
    """Odometry and paths in, commands and diagnostics out; see the module docstring.

    ``values`` are schema parameter values; ``initial_command`` [v, alpha], when given, is
    what the rate limits start from instead of the first odometry's motion (an offline run
    that knows the applied input).
    """

    def __init__(self, values: Mapping[str, Any], initial_command: FloatArray | None = None
                 ) -> None:
        self.values = with_defaults(values)
        self.settings = MpcSettings.from_parameters(self.values)
        self.tracker = self._new_tracker()
        self.initial_command = initial_command
        self.command = np.zeros(2)  # last command sent [v, alpha]
        self.started = False
        self.fallback_count = 0
        self.path_frame: str | None = None  # frame of the tracked path; None: no path yet
        self.path_problem = ""  # why the last path was refused
        self._path: PreparedPath | None = None  # the path tracked (or refused) now
        self._answered: tuple[FixKey, FloatArray] | None = None  # last odometry key, command
        self._last_fix: Fix | None = None  # the last odometry driven on
        # The newest odometry readable as the antenna's (finite, fresh, its child frame), also
        # one answered with a stop: what a replan continues from.
        self._measured: Fix | None = None
        self._last_horizon: FloatArray | None = None  # (N+1, 3) reference states used last
        self.last_received: float | None = None  # s, watchdog clock, last odometry received
        self.halted = ""  # why the robot is held stopped until a new path ("" if it is not)
        # A FollowPath goal came and its path is not the tracked one yet (being built).
        self.goal_waiting = False
        # The stack's speed limit as received (value, percentage); None: none came.
        self.speed_limit_request: tuple[float, bool] | None = None
        self.costmap: Costmap | None = None  # the newest costmap taken (use_costmap)
        self.frames = FrameTree()  # /tf and /tf_static: the costmap's frame to the path's
        # Path-frame poses -> the costmap's frame, as the last refusal check found it.
        self._costmap_transform = IDENTITY
        self.footprint = footprint_polygon(self.values)  # (P, 2) m, rear-axle frame
        self.blocked: Blocked | None = None  # the obstacle the robot stops for
        self._blocked_since: float | None = None  # s: kept across a new path's first check
        # (step, odometry time (s), clock (s), goal judged): a step whose plan check is due
        self._unchecked: tuple[TrackingStep, float, float, bool] | None = None
        self._unchecked_since: float | None = None  # s: since when no costmap could check
        self._now = -math.inf  # s, the latest clock reading of a decision (ramps start there)
        self.goal_check: GoalChecker | None = None  # the tracked path's last pose, judged
        self.progress = ProgressChecker.from_parameters(self.values)

    def _new_tracker(self) -> MpcTracker:
        return MpcTracker(self.settings, delay_compensation=self.values["delay_compensation"],
                          measurement_filter_time=self.values["measurement_filter_time"],
                          use_measured_twist=self.values["use_measured_twist"])

    @property
    def topic_path_replaces_goal(self) -> bool:
        """Whether a path on reference_path ends a running FollowPath goal and is tracked.

        One "newest wins" slot by default (``reference_path_during_goal: replace``); with
        ``ignore`` the goal holds and the topic's path is dropped.
        """
        return bool(self.values["reference_path_during_goal"] == "replace")

    @property
    def use_costmap(self) -> bool:
        """Whether plans are checked against a costmap (and one is needed to drive)."""
        return bool(self.values["use_costmap"])

    @property
    def odom_timeout(self) -> float:
        """Oldest odometry (s) still driven on."""
        return float(self.values["odom_timeout"])

    # -- paths -----------------------------------------------------------------------------
    def receive_path(self, poses: FloatArray, stamps: FloatArray | None, frame_id: str,
                     stamp_ns: int = 0, goal: bool = False) -> PathOutcome:
        """Track the path of antenna ``poses`` (K, 3) (timed when ``stamps`` (K,) s are given).

        ``stamp_ns`` is the path message's header stamp, which names it in step records;
        ``goal``: it is the path of the FollowPath goal that came last.
        """
        prepared = build_unless_tracked(np.asarray(poses, dtype=float), stamps, frame_id,
                                        stamp_ns, self.values, self._path)
        if prepared is None:
            return self.unchanged(goal)
        return self.use_path(prepared, goal=goal)

    def goal_started(self) -> None:
        """A FollowPath goal came; its path is on its way (built off the control thread).

        Until that path is swapped in (:meth:`use_path` or :meth:`unchanged` with ``goal``),
        the loop drives on the previous path, and what it decides there (the goal reached, a
        robot too far from it, a refused path) or the odometry's silence is not this goal's
        outcome: :meth:`goal_report` reports the goal as running, without a distance.
        """
        self.goal_waiting = True

    @property
    def path_stamp_ns(self) -> int | None:
        """Header stamp (ns) of the path message tracked (or refused) now; None: no path."""
        return None if self._path is None else self._path.stamp_ns

    def unchanged(self, goal: bool = False) -> PathOutcome:
        """The outcome of a path re-sent unchanged.

        ``goal``: a FollowPath goal's path, which is then the tracked one; it ends a halt (a
        new goal is a request to drive, also on the path of the goal canceled before).
        """
        if goal:
            self.goal_waiting = False
            self.halted = ""
        path = self._path
        if path is not None and path.reference is None:
            return PathOutcome(False, f"reference path refused, not driving: {path.problem}",
                               changed=False)
        return PathOutcome(True, "the same path again: nothing to rebuild", changed=False)

    def use_path(self, prepared: PreparedPath, replan: bool | None = None, goal: bool = False
                 ) -> PathOutcome:
        """Swap in a prepared path: a replan continues from the robot's progress and speed.

        ``replan`` None: whether a path is being tracked decides. ``goal``: the path of the
        FollowPath goal that came last (see :meth:`goal_started`).
        """
        self.halted = ""
        if goal:
            self.goal_waiting = False
        if self.blocked is not None and not self._same_route(prepared):
            # A path around the obstacle: its plans are checked afresh, and a path still
            # blocked keeps counting toward collision_timeout from the first block.
            self._blocked_since, self.blocked = self.blocked.since, None
            self.tracker.stop_cap = NO_CAP
        if prepared.reference is None:
            self._path, self.goal_check = prepared, None
            self.track(None, prepared.frame_id, prepared.problem)
            return PathOutcome(False, f"reference path refused, not driving: {prepared.problem}")
        previous = self.tracker.reference
        self._path = prepared
        self.path_frame, self.path_problem = prepared.frame_id, ""
        # A new path is a new goal pose, judged afresh (Nav2 resets its goal checker on each).
        self.goal_check = GoalChecker.for_path(prepared.poses, self.values)
        kind = "timed trajectory" if prepared.stamps is not None else "path"
        message = f"new {kind}: {len(prepared.poses)} poses in frame '{prepared.frame_id}'"
        notes = getattr(prepared.reference, "notes", ())
        if notes:  # said once per path: a detour around an undrivable turn, smoothed jitter
            message += "; " + "; ".join(notes)
        fix = self._measured
        replan = previous is not None if replan is None else replan
        if not replan or fix is None or not self.started:
            self.tracker.set_reference(prepared.reference)
            self.progress.reset()  # a replan keeps the baseline, as Nav2's within a goal
            return PathOutcome(True, message)
        # The newest measurement, not the last odometry driven on: after a cancel the robot
        # stopped while its odometry got stops (the goal after it said "continuing at 2 m/s"
        # at rest and its commands ramped at the 2 m/s^2 hard limit, not the profile's).
        # The wheel speed less its learnt bias: read raw, a wheel speed 0.15 m/s high at rest
        # on a cusp sent a replanned robot back onto the leg it had just finished.
        speed = self.tracker.wheel_speed(float(self._measured_motion(fix)[0]))
        self.tracker.continue_on(prepared.reference, fix.time, speed,
                                 keep_plan=self._plan_agrees(prepared.reference),
                                 state=fix.state)
        return PathOutcome(True, message + f", continuing at {speed:.3g} m/s")

    def _same_route(self, prepared: PreparedPath) -> bool:
        """Whether ``prepared`` passes within SAME_ROUTE_M of the blocked pose (or is the path).

        A planner re-sending its route (Nav2 replans at 1 Hz) keeps the stop before the
        obstacle: checked afresh, each replan would let the car creep up to it.
        """
        path = self._path
        if path is not None and path.same_path(prepared.poses, prepared.stamps,
                                               prepared.frame_id):
            return True
        distance = getattr(prepared.reference, "cross_track_distance", None)
        if self.blocked is None or distance is None:
            return False
        x, y, yaw = (float(value) for value in self.blocked.pose)
        antenna = np.array(self.settings.geometry.antenna(x, y, yaw))
        return bool(distance(antenna[None], within=SAME_ROUTE_M)[0] <= SAME_ROUTE_M)

    def _plan_agrees(self, reference: Reference) -> bool:
        """Whether ``reference`` passes within PLAN_AGREEMENT_M of the last horizon's states."""
        last = self._last_horizon
        distance = getattr(reference, "cross_track_distance", None)
        if last is None or distance is None:
            return False
        return bool(np.max(distance(last[:, :2], within=PLAN_AGREEMENT_M)) <= PLAN_AGREEMENT_M)

    def track(self, reference: Reference | None, frame_id: str, problem: str = "") -> None:
        """Track ``reference`` given in ``frame_id`` (None with ``problem``: a refused one)."""
        self.path_frame = frame_id
        self.path_problem = problem
        self.tracker.set_reference(reference)

    # -- parameters ------------------------------------------------------------------------
    def path_rebuild_needed(self, values: Mapping[str, Any]) -> bool:
        """Whether ``values`` change the reference of the path tracked now (it must be rebuilt).

        See :func:`path_rebuild_needed`; False while no path has come.
        """
        return self._path is not None and path_rebuild_needed(self.values, values)

    def set_parameters(self, values: Mapping[str, Any], prepared: PreparedPath | None = None,
                       goal: bool = False) -> PathOutcome | None:
        """New parameter values: a tracker with them, continuing from the last command sent.

        The path tracked now goes on as a replan: rebuilt with the new values when they change
        it (:meth:`path_rebuild_needed`), here, or ``prepared``, that path already built with
        them off the control thread (the node's worker), swapped in with them (``goal``: the
        path of the FollowPath goal that came last). The outcome of the path's swap; None while
        no path has come.
        """
        rebuild = self.path_rebuild_needed(values)
        goal = goal and prepared is not None  # else the tracked path goes on
        previous = self.tracker.previous_command
        tracking = self.tracker.reference is not None
        cap, stop = self.tracker.speed_cap, self.tracker.stop_cap
        self.values = with_defaults(values)
        self.settings = MpcSettings.from_parameters(self.values)
        self.footprint = footprint_polygon(self.values)
        baseline, self.progress = self.progress.baseline, ProgressChecker.from_parameters(
            self.values)
        self.progress.baseline = baseline  # the time without progress counts on
        self.tracker = self._new_tracker()
        if previous is not None:
            self.tracker.start_from(previous)
        self.tracker.speed_cap, self.tracker.stop_cap = cap, stop
        if self.speed_limit_request is not None:  # a percentage of a new speed_limit, new ramps
            self._limit_toward(limit_speed(*self.speed_limit_request, self.settings.speed_limit))
        path = self._path
        if prepared is None and path is not None and rebuild:
            prepared = prepare_path(path.poses, path.stamps, path.frame_id, self.values,
                                    path.stamp_ns)
        if prepared is None:
            prepared = path
        if prepared is None:
            return None
        return self.use_path(prepared, replan=tracking, goal=goal)

    # -- speed limits ----------------------------------------------------------------------
    def receive_speed_limit(self, value: float, percentage: bool, now_ns: int) -> LimitOutcome:
        """A speed limit of the stack at ``now_ns`` (ns): bounds the next steps' speeds.

        ``value`` is percent of ``speed_limit`` (``percentage``) or m/s, 0 for no limit. A
        value that is no limit (negative, NaN, above 100 % or any vehicle's speed) is refused
        and the previous limit holds: lifting it could speed the robot up in a slow zone on a
        garbled message, and a stop would halt it on a message that asks for no stop.
        A limit taken comes with its step record (the clock to the nanosecond), which
        replay-check feeds back here.
        """
        from mpc_tracker.control.step_record import SPEED_LIMIT, StepRecord

        now = now_ns * 1e-9
        speed_limit = self.settings.speed_limit
        try:
            target = limit_speed(value, percentage, speed_limit)
        except SpeedLimitError as error:
            return LimitOutcome(False, f"{error}: ignored, the previous limit holds ("
                                       f"{self._describe_limit()})")
        self._now = now
        self.speed_limit_request = (float(value), bool(percentage))
        cap = self._limit_toward(target)
        unit = " %" if percentage else " m/s"
        if math.isinf(target):
            what = "speed limit lifted (0: no limit)"
        elif target >= speed_limit:
            what = f"speed limit {value:g}{unit}: not below speed_limit {speed_limit:g} m/s"
        else:
            what = f"speed limit {target:.4g} m/s" + (f" ({value:g} %)" if percentage else "")
        if cap.start_time == now and cap.start_speed != cap.target:
            way = "braking" if cap.start_speed > cap.target else "speeding up"
            what += f": {way} from {cap.start_speed:.3g} m/s at {cap.rate:g} m/s^2"
        record = StepRecord(now_ns, None, self.path_stamp_ns, SPEED_LIMIT,
                            speed_limit=float(value), percentage=bool(percentage))
        return LimitOutcome(True, what, record)

    def _limit_toward(self, target: float) -> SpeedCap:
        """The tracker's speed cap toward ``target`` (m/s), from now and the last command."""
        values = self.values
        hard = float(values["acceleration_limit"])  # a ramp the MPC's rate limit can follow
        cap = self.tracker.speed_cap.toward(
            target, self._now, float(self.command[0]),
            min(float(values["path_deceleration_limit"]), hard),
            min(float(values["path_acceleration_limit"]), hard))
        self.tracker.speed_cap = cap
        return cap

    def _describe_limit(self) -> str:
        """The limit in force, for a person."""
        request = self.speed_limit_request
        target = self.tracker.speed_cap.target
        if request is None or math.isinf(target):
            return "none"
        return f"{target:.4g} m/s" + (f", {request[0]:g} %" if request[1] else "")

    # -- costmaps --------------------------------------------------------------------------
    def receive_costmap(self, frame_id: str, stamp: float, resolution: float, width: int,
                        height: int, origin: tuple[float, float, float], data: ArrayLike
                        ) -> CostmapOutcome:
        """An OccupancyGrid's fields: the costmap later plans are checked against.

        One that describes no costmap (NaN or zero resolution, no cells, data not width x
        height) is refused: the previous one holds (with its age, so a costmap that stops
        coming still stops the robot). One in another frame than the path's is placed
        through the transforms :meth:`receive_transform` took, at each check.
        """
        try:
            costmap = Costmap.from_grid(frame_id, stamp, resolution, width, height, origin,
                                        data, int(self.values["collision_cost_threshold"]))
        except CostmapError as error:
            return CostmapOutcome(False, f"{error}: refused, {self._describe_costmap()}")
        first = self.costmap is None
        self.costmap = costmap
        return CostmapOutcome(True, f"costmap {width} x {height} cells of {resolution:g} m in "
                                    f"'{frame_id}', {int(costmap.counts[-1, -1])} obstacle cells"
                              if first else "")

    def receive_costmap_update(self, frame_id: str, stamp: float, x: int, y: int, width: int,
                               height: int, data: Any) -> CostmapOutcome:
        """An OccupancyGridUpdate's fields: cells of the costmap in force replaced, fresh.

        One that cannot update it (no costmap yet, another frame, cells outside it, data not
        width x height) is refused: the costmap in force holds, with its age.
        """
        if self.costmap is None:
            return CostmapOutcome(False, "costmap update before any costmap: refused, no "
                                         "costmap yet")
        try:
            self.costmap = self.costmap.updated(frame_id, stamp, x, y, width, height, data,
                                                int(self.values["collision_cost_threshold"]))
        except CostmapError as error:
            return CostmapOutcome(False, f"{error}: refused, {self._describe_costmap()}")
        return CostmapOutcome(True, "")

    def _describe_costmap(self) -> str:
        """The costmap in force, for a person."""
        if self.costmap is None:
            return "no costmap yet"
        return f"the previous costmap (stamped {self.costmap.stamp:.3f} s) holds"

    def _costmap_refusal(self, now: float) -> tuple[str, str, str] | None:
        """(reason, level, message) when plans cannot be checked: no fresh costmap to check."""
        costmap = self.costmap
        if costmap is None:
            return "costmap", "warn", "no costmap on local_costmap/costmap yet: stopped"
        timeout = float(self.values["costmap_timeout"])
        age = now - costmap.stamp
        if timeout > 0.0 and age > timeout:
            return "costmap", "warn", (
                f"costmap is {age:.3g} s old (costmap_timeout {timeout:g} s): stopped")
        try:  # the plan (path frame) onto the costmap (its frame)
            lookup = self.frames.lookup(costmap.frame_id, str(self.path_frame))
        except FrameError as error:
            return "costmap_frames", "error", (
                f"costmap frame '{costmap.frame_id}' is not the path frame "
                f"'{self.path_frame}': {error}: stopped")
        timeout = float(self.values["transform_timeout"])
        age = now - lookup.stamp
        if timeout > 0.0 and age > timeout:
            return "costmap", "warn", (
                f"transform {lookup.chain} is {age:.3g} s old (transform_timeout "
                f"{timeout:g} s): stopped")
        self._costmap_transform = lookup.transform
        return None

    def _lasting(self, refusal: tuple[str, str, str] | None, now: float
                 ) -> tuple[str, str, str] | None:
        """A costmap refusal that has lasted ``collision_timeout``: one that ends a goal.

        A costmap that stops coming, or cannot be placed under the plan, stops the robot at
        once; a FollowPath goal would wait forever, so after as long as a blocked path it
        ends (CONTROLLER_TIMED_OUT, or TF_ERROR when the frames are not linked).
        """
        if refusal is None:
            self._unchecked_since = None
            return None
        if self._unchecked_since is None:
            self._unchecked_since = now
        timeout = float(self.values["collision_timeout"])
        lasted = now - self._unchecked_since
        if lasted < timeout:
            return refusal
        reason, level, message = refusal
        return LASTING_COSTMAP_REFUSALS[reason], level, (
            f"{message.removesuffix(': stopped')} for {lasted:.3g} s "
            f"(collision_timeout {timeout:g} s): stopped")

    # -- transforms ------------------------------------------------------------------------
    def receive_transform(self, parent: str, child: str, x: float, y: float, yaw: float,
                          stamp: float, static: bool) -> str:
        """One /tf or /tf_static transform (child's planar pose in parent); "" or a refusal.

        Used to put a costmap in another frame than the path's under the plan; a transform
        that cannot be one is refused and the tree keeps what it had.
        """
        try:
            self.frames.receive(parent, child, x, y, yaw, stamp, static)
        except FrameError as error:
            return f"{error}: refused"
        return ""

    def _check_plan(self, step: TrackingStep, time: float, now: float) -> PlanCheck | None:
        """The collision check of a step's plan at ``time`` (s, odometry), ``now`` (s, clock).

        The first colliding pose's arc from the plan's start, less one plan step (the last
        free pose), is the distance to stop in: a stop cap from the plan's time (after the
        delay), from the next step on. It holds while the blocked pose stays blocked (the
        capped plans stop short of it, so they cannot tell); then the speed ramps up again.
        """
        mpc = step.mpc
        costmap = self.costmap
        if mpc is None or costmap is None or not np.all(np.isfinite(mpc.predicted_states)):
            return None
        states = mpc.predicted_states
        rear_x, rear_y = self.settings.geometry.rear_axle(states[:, 0], states[:, 1],
                                                          states[:, 2])
        poses = self._costmap_transform.apply(np.column_stack((rear_x, rear_y, states[:, 2])))
        hits = colliding_poses(costmap, self.footprint, poses)
        tracker, values = self.tracker, self.values
        delay = tracker.delay_compensation
        plan_time = time + delay
        blocked = self.blocked
        still = blocked is not None and bool(
            colliding_poses(costmap, self.footprint, blocked.pose[None])[0])
        if not hits.any():
            self._blocked_since = None
            if blocked is None:
                return PlanCheck("ok", "", "", {"collision": "clear"})
            if not still:  # the obstacle went: speed up again as after a speed limit
                hard = float(values["acceleration_limit"])
                tracker.stop_cap = tracker.stop_cap.toward(
                    math.inf, plan_time, float(step.command[0]),
                    min(float(values["path_deceleration_limit"]), hard),
                    min(float(values["path_acceleration_limit"]), hard))
                self.blocked = None
                return PlanCheck("ok", "the obstacle on the plan is gone: driving on", "",
                                 {"collision": "clear"})
        first = int(np.argmax(hits)) if hits.any() else -1
        if blocked is None:
            since = now if self._blocked_since is None else self._blocked_since
            blocked = self.blocked = Blocked(poses[first], since)
            self._blocked_since = None
        report: dict[str, Any] = {"collision": "blocked", "blocked_s": now - blocked.since}
        level, reason = "warn", "collision"
        if first >= 0:
            distance = float(path_lengths(poses)[max(first - 1, 0)])
            hard = float(values["acceleration_limit"])
            brake = stop_cap(distance, plan_time, float(step.command[0]),
                             min(float(values["path_deceleration_limit"]), hard), hard)
            if remaining_distance(tracker.stop_cap, plan_time) > distance:
                tracker.stop_cap = brake.cap
            time_to_collision = first * self.settings.step_time + delay
            report.update(time_to_collision_s=time_to_collision, obstacle_distance_m=distance,
                          braking_mps2=brake.deceleration, overshoot_m=brake.overshoot)
            message = (f"obstacle on the plan in {time_to_collision:.3g} s (pose {first}, "
                       f"stop within {distance:.3g} m): braking at {brake.deceleration:.3g} "
                       "m/s^2")
            if brake.overshoot > 0.0:
                level = "error"
                message += f", cannot stop before it: {brake.overshoot:.3g} m past it"
        else:
            message = (f"path blocked by an obstacle for {now - blocked.since:.3g} s: "
                       "stopping before it")
        timeout = float(values["collision_timeout"])
        if now - blocked.since >= timeout:
            reason = "blocked"
            message = (f"path blocked by an obstacle for {now - blocked.since:.3g} s "
                       f"(collision_timeout {timeout:g} s): stopped before it")
        return PlanCheck(level, message, reason, report)

    # -- odometry --------------------------------------------------------------------------
    def receive_odometry(self, fix: Fix, now: float, received: float | None = None
                         ) -> Decision:
        """The answer to one odometry received at ``now`` (s, the clock stamps are on).

        ``received`` (s) is the time on the watchdog's clock (the node's steady clock, which
        runs on when a sim clock stops); default ``now``. The step and its plan's collision
        check at once: :meth:`step_odometry`, then :meth:`check_step`.
        """
        return self.check_step(self.step_odometry(fix, now, received))

    def step_odometry(self, fix: Fix, now: float, received: float | None = None
                      ) -> Decision:
        """:meth:`receive_odometry` up to the command; :meth:`check_step` must follow.

        The plan's collision check changes what this step reports and the next steps' speed
        (a stop cap), never this step's command, so the node sends the command in between
        and the check is not in the odometry -> command latency. The progress check reads
        the obstacle found by the previous step's collision check.
        """
        self._settle_check()
        key = fix.key
        # Any odometry shows the sensor is alive (a frozen one fails the age check instead).
        self.last_received = now if received is None else received
        if self._answered is not None and self._answered[0] == key and (
            now - fix.time <= self.odom_timeout
        ):
            return Decision(self._answered[1], "ok", "repeated odometry", repeated=True)
        self._now = now  # a decision's clock (a repeat is none, and no step record has it)
        if self.path_frame is None:
            return Decision(None, "warn", "waiting for reference_path: not commanding",
                            reason="waiting")
        refusal = self._odometry_refusal(fix, now)
        if refusal is not None:
            return self._stop(key, *refusal)
        fix = self.antenna_fix(fix)
        self._measured = fix
        refusal = self._tracking_refusal(fix)
        if refusal is None and self.use_costmap:
            refusal = self._lasting(self._costmap_refusal(now), now)
        if refusal is not None:
            return self._stop(key, *refusal)
        if not self.started:
            self.tracker.start_from(self._start_command(fix))
            self.started = True
        twist = self._wheel_twist(fix) if self.tracker.use_measured_twist else None
        step = self.tracker.step(fix.time, fix.state, twist)
        self._last_fix = fix
        self._last_horizon = None if step.reference is None else step.reference.states
        if step.mpc is not None and step.mpc.status.is_fallback:
            self.fallback_count += 1
        self._sent(step.command, key)
        level = STATUS_LEVELS.get(step.status, "warn")
        reason = "" if level == "ok" else step.status
        message = step.message or "tracking"
        judged = step.status == "goal_reached" and self.goal_check is not None
        if self.use_costmap:
            self._unchecked = (step, fix.time, now, judged)
        stuck = self._progress_problem(step, fix)
        if stuck:  # said once; the halt's own line repeats a shorter reason
            self.halted = "no progress within movement_time_allowance, waiting for a new path"
            return self._stop(key, "progress", "warn", stuck)
        extra = None
        if judged and self.goal_check is not None:
            level, message, reason, extra = self._judge_goal(self.goal_check, fix)
        return StepDecision(self.command, level, message, reason, step, fix.state,
                            self.fallback_count, self.settings.step_time, extra)

    def check_step(self, decision: Decision) -> Decision:
        """The decision of :meth:`step_odometry` with its plan's collision check made.

        The check's warning replaces the step's own unless that is an error or the goal's
        verdict; its values join the diagnostics. Without a step to check: ``decision``.
        """
        pending, self._unchecked = self._unchecked, None
        if pending is None:
            return decision
        step, time, now, judged = pending
        check = self._check_plan(step, time, now)
        if check is None or not isinstance(decision, StepDecision) or decision.command is None:
            return decision
        level, message, reason = decision.level, decision.message, decision.reason
        if check.reason and level != "error" and not judged:
            level, message, reason = check.level, check.message, check.reason
        state, fallback_count, step_time, extra = decision.reported
        return StepDecision(decision.command, level, message, reason, decision.step, state,
                            fallback_count, step_time, {**check.values, **(extra or {})})

    def _settle_check(self) -> None:
        """A step left unchecked (a caller without check_step) is checked before the next."""
        if self._unchecked is not None:
            self.check_step(Decision(None, "ok", ""))

    def _judge_goal(self, checker: GoalChecker, fix: Fix
                    ) -> tuple[str, str, str, dict[str, Any]]:
        """(level, message, reason, diagnostics) of a step at the end of the path.

        Reached: as today. Not reached while the robot still rolls: it may yet get there.
        Not reached once it is stopped: a car cannot turn in place, so it stays missed.
        """
        verdict = checker.check(fix.state)
        values: dict[str, Any] = {"goal_position_error_m": verdict.position_error,
                                  "goal_heading_error_rad": verdict.heading_error}
        if verdict.reached:
            return "ok", "goal reached", "", {**values, "goal": "reached"}
        problem = verdict.describe(checker)
        # At rest as a cusp's switch judges it (the wheel speed less its learnt bias, or stop
        # commands settled, for CUSP_STOP_HOLD_S): read raw, a wheel speed biased by 0.15 m/s
        # held the verdict at "stopping" for ever, the FollowPath goal never ending.
        if not self.tracker.at_rest:
            return ("ok", f"at the end of the path, stopping: {problem}", "",
                    {**values, "goal": "stopping"})
        return ("error", f"stopped at the end of the path outside the goal tolerances: "
                         f"{problem}; a car cannot turn in place, so the goal is not reached "
                         "(a new path must get it there)", "goal_missed",
                {**values, "goal": "missed"})

    def _progress_problem(self, step: TrackingStep, fix: Fix) -> str:
        """Why the robot is stopped for making no progress ("" while it makes some).

        Only while the path asks it to move: not a step that holds it (the end, a cusp's
        steering at rest, a reference warning), not stopped for an obstacle, not on a
        reference too slow to make the progress asked (see goal_checks).
        """
        checker, reference = self.progress, step.reference
        held = (step.mpc is None or self.blocked is not None or reference is None
                or float(np.max(np.abs(reference.inputs[:, 0]), initial=0.0))
                < checker.slowest_progress)
        if held:
            checker.pause(fix.state[:2], fix.time)
            return ""
        waited = checker.check(fix.state[:2], fix.time)
        if waited is None:
            return ""
        return (f"no progress: the robot moved less than {checker.radius:g} m "
                f"(required_movement_radius) in {waited:.3g} s (movement_time_allowance "
                f"{checker.allowance:g} s): stopped until a new path")

    @property
    def odometry_frame(self) -> str:
        """The child frame odometry must have: the antenna's or base_link's."""
        if self.values["odometry_point"] == "base_link":
            return str(self.values["base_frame"])
        return str(self.values["antenna_frame"])

    def antenna_fix(self, fix: Fix) -> Fix:
        """The odometry as the antenna's: base_link odometry moved through (a, b)."""
        if self.values["odometry_point"] != "base_link":
            return fix
        state, twist = antenna_of_base(fix.state, fix.twist, self.settings.geometry)
        return Fix(fix.stamp_ns, fix.frame_id, fix.child_frame_id, state, twist)

    def _start_command(self, fix: Fix) -> FloatArray:
        """What the rate limits start from: the given command, else the measured motion."""
        if self.initial_command is not None:
            return np.asarray(self.initial_command, dtype=float)
        return self._measured_motion(fix)

    def _wheel_twist(self, fix: Fix) -> FloatArray:
        """[rear-axle speed, yaw rate] of the antenna odometry's twist (see antenna_motion)."""
        yaw_rate = float(fix.twist[2])
        return np.array([antenna_motion(fix.twist[0], yaw_rate, self.settings.geometry)[0],
                         yaw_rate])

    def _measured_motion(self, fix: Fix) -> FloatArray:
        """[v, alpha] from the odometry's twist; steering 0 below START_SPEED."""
        motion = antenna_motion(fix.twist[0], fix.twist[2], self.settings.geometry)
        if abs(motion[0]) < START_SPEED:
            motion[1] = 0.0
        return motion

    def _odometry_refusal(self, fix: Fix, now: float) -> tuple[str, str, str] | None:
        """(reason, level, message) when this odometry cannot be read as the antenna's."""
        # Scalar checks: numpy's isfinite on these three numbers took 3x as long after the
        # 20 ms wait between messages.
        if not all(map(math.isfinite, fix.state)):
            return "nonfinite", "warn", (
                f"odometry pose contains NaN or Inf: {format_numbers(fix.state)}")
        if not all(map(math.isfinite, fix.twist)):
            return "nonfinite", "warn", (
                f"odometry twist contains NaN or Inf: {format_numbers(fix.twist)}")
        age = now - fix.time
        if age > self.odom_timeout:
            return "stale", "warn", (
                f"odometry is {age:.3g} s old (odom_timeout {self.odom_timeout:g} s)")
        ahead = float(self.values["odom_future_tolerance"])
        if -age > ahead + STAMP_ROUNDING:
            return "future", "error", (
                f"odometry is stamped {-age:.3g} s ahead of the clock "
                f"(odom_future_tolerance {ahead:g} s)")
        expected = self.odometry_frame
        if fix.child_frame_id != expected:
            return "child_frame", "error", (
                f"odometry child_frame_id '{fix.child_frame_id}' is not '{expected}' "
                f"(odometry_point {self.values['odometry_point']}): refusing it")
        return None

    def _tracking_refusal(self, fix: Fix) -> tuple[str, str, str] | None:
        """(reason, level, message) when this (readable) odometry must not be driven on."""
        if self.path_frame != fix.frame_id:
            return "frame", "error", (
                f"path frame '{self.path_frame}' differs from odometry frame '{fix.frame_id}' "
                "(no TF here): refusing the path")
        if self.path_problem:
            return "path", "warn", f"reference path refused: {self.path_problem}"
        if self.halted:
            return "halted", "warn", f"stopped: {self.halted}"
        return None

    def halt(self, reason: str) -> Decision:
        """Stop now and on every odometry until a new path arrives (a cancelled goal)."""
        self.halted = reason
        return self._stop(None, "halted", "warn", f"stopped: {reason}")

    def pause(self, reason: str) -> Decision:
        """Stop now and keep the path: a paused (deactivated) controller hears no odometry.

        The next odometry after it plans from rest, as after any stop.
        """
        return self._stop(None, "paused", "warn", f"stopped: {reason}")

    def odometry_silent(self, now: float, since: float) -> bool:
        """Whether no odometry came for ``odom_timeout`` until ``now`` (watchdog clock, s).

        Counted from ``since`` (a goal's start) when none came after it.
        """
        last = since if self.last_received is None else max(self.last_received, since)
        return now - last > self.odom_timeout

    def goal_report(self, decision: Decision) -> GoalReport:
        """Feedback for a FollowPath goal after ``decision``, and its outcome if it ended.

        Succeeded at the goal within the goal tolerances; aborted when the path is refused or
        ends short of the goal (a cusp, an undrivable turn), the robot is too far from it or
        stopped at its end outside the tolerances, made no progress, the odometry is in the
        wrong frame, or it stopped coming. A single unreadable or non-finite odometry only
        stops.
        While the goal's path is not the tracked one yet (:meth:`goal_started`): running, at
        an unknown distance.
        """
        fix = self._measured
        speed = math.nan if fix is None else float(self._measured_motion(fix)[0])
        if self.goal_waiting:
            return GoalReport(math.nan, speed)
        distance = self._distance_to_goal()
        error = GOAL_ERRORS.get(decision.reason, "")
        if error:
            return GoalReport(distance, speed, error, decision.message)
        step = decision.step
        if step is None:
            return GoalReport(distance, speed)
        if step.status == "goal_reached":
            if decision.values.get("goal", "reached") != "reached":
                return GoalReport(distance, speed)  # still rolling to a stop
            return GoalReport(0.0, speed, SUCCEEDED, "goal reached")
        if step.status == "reference_warning":
            reference = self.tracker.reference
            short = reference is None or step.message == getattr(reference, "end_warning", "")
            return GoalReport(distance, speed, "INVALID_PATH" if short else "NO_VALID_CONTROL",
                              step.message)
        return GoalReport(distance, speed)

    def _distance_to_goal(self) -> float:
        """Arc length (m) from the robot's progress to the end of the path; NaN unknown."""
        path = self._path
        if path is None or path.reference is None or len(path.poses) == 0:
            return math.nan
        remaining = getattr(path.reference, "distance_to_goal", None)  # a path with cusps
        if remaining is not None and math.isfinite(remaining(self.tracker.progress)):
            return float(remaining(self.tracker.progress))
        geometry = getattr(path.reference, "path", None)
        arc = getattr(self.tracker.progress, "arc_m", None)
        progress = math.nan if arc is None else float(arc)
        if geometry is not None and not geometry.closed and math.isfinite(progress):
            return max(0.0, float(geometry.length) - progress)
        fix = self._last_fix
        if fix is None:
            return math.nan
        return float(np.hypot(*(path.poses[-1, :2] - fix.state[:2])))

    def unreadable(self, problem: str) -> Decision:
        """An odometry message that could not be decoded: stop."""
        return self._stop(None, "unreadable", "error", f"odometry could not be read: {problem}")

    def watchdog(self, now: float) -> Decision | None:
        """A stop when a moving robot has had no odometry for ``odom_timeout`` at ``now``.

        ``now`` (s) is on the clock of ``received`` in :meth:`receive_odometry`.
        """
        last = self.last_received
        if last is None or self.command[0] == 0.0 or now - last <= self.odom_timeout:
            return None
        return self.silence_stop()

    def silence_stop(self) -> Decision:
        """The watchdog's stop (also replayed from a record of it)."""
        return self._stop(None, "silence", "warn",
                          f"no odometry for more than {self.odom_timeout:g} s: stopping")

    def final_stop(self) -> FloatArray:
        """The command for shutdown: stop, steering held."""
        self._answered = None
        self.command = np.array([0.0, self.command[1]])
        return self.command

    # -- shared ----------------------------------------------------------------------------
    def _sent(self, command: FloatArray, key: FixKey | None) -> None:
        self.command = np.asarray(command, dtype=float)
        self._answered = None if key is None else (key, self.command)

    def _stop(self, key: FixKey | None, reason: str, level: str, message: str) -> Decision:
        """Speed 0 with the steering held; the rate limits restart from it."""
        command = np.array([0.0, self.command[1]])
        self._sent(command, key)
        self.tracker.start_from(command)
        self.progress.reset()  # not driven: the next tracking step starts a baseline
        values = {"fallback_count": self.fallback_count, "status": "stopped",
                  "speed_mps": 0.0, "steering_angle_rad": float(command[1])}
        return Decision(command, level, message, values, reason)

