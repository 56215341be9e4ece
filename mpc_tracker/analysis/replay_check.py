# SPDX-License-Identifier: Apache-2.0
"""Regression against a recorded run: the controller's control loop fed the bag's inputs.

Each odometry of the bag goes, in log-time order with the paths received before it, through
:class:`~mpc_tracker.control.control_loop.ControlLoop`, the class that makes the controller node's
decisions, and each path and parameter change through
:class:`~mpc_tracker.control.path_updates.PathUpdates`, the node's path-update state machine
(its builds finish at once here); an offline run's loop starts its rate limits from the command
the bag says it started from. A parameter change the path updates apply otherwise than the
bag's step record says (with another path) fails the check.

The resulting commands are compared with the recorded ones (same stamp) as speed, yaw rate
and steering angle: a TwistStamped carries speed ``linear.x`` and yaw rate
``angular.z``, its steering angle is compared where the speed is not zero; an
AckermannDriveStamped carries speed and steering angle, its yaw rate follows from them.

Unstamped commands (``command_type twist``: geometry_msgs/Twist on cmd_vel) are compared
where the bag has the controller's step records and the send times of them and the commands
(our recorder keeps them): the controller sends each step's command just before its record,
so the send order says which step sent which command (RecordedRun.command_pairing "send
time"). Without them a bag says only when each command reached the recorder, a guess where the
comparison must be exact: refused.

A realtime controller's decisions depend on when each message reached it, which only its step
records (``controller/steps``) keep: without them a realtime bag replays in log-time order,
which is exact only by luck, and the result says so (:attr:`ReplayCheck.inexact`). A run with
``use_costmap`` is refused: its costmaps are not in the step records.

The odometry's age is taken against its own stamp: a run that stopped for old odometry shows
up as a difference. The controller never commands without a path, so a first path logged
after the first command reached the recorder late (it discovered the path publisher after the
controller did): it counts from the start.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.analysis.evaluation import (
    OdometrySample,
    PathSample,
    RecordedRun,
    reference_of,
)
from mpc_tracker.bag import BagError
from mpc_tracker.bag.run_bag import CONTROLLER_NODE, RunTopic
from mpc_tracker.control.control_loop import ControlLoop, Fix
from mpc_tracker.control.path_updates import ImmediateBuilds, PathUpdates
from mpc_tracker.control.step_record import (
    PARAMETERS,
    SILENCE,
    SPEED_LIMIT,
    UNREADABLE,
    StepRecord,
)
from mpc_tracker.control.vehicle_frame import STANDSTILL_SPEED
from mpc_tracker.messages import command_twist
from mpc_tracker.topics import STEPS

STEPS_TOPIC = RunTopic(STEPS, CONTROLLER_NODE).name()  # /controller/steps


@dataclass(frozen=True)
class Difference:
    """The largest difference of one quantity and where it occurred."""

    value: float
    time: float  # s, stamp of the step

    def describe(self, unit: str) -> str:
        """E.g. ``3.2e-12 m/s at t = 4.100 s``."""
        if math.isnan(self.time):
            return "none compared"
        return f"{self.value:.3g} {unit} at t = {self.time:.3f} s"


@dataclass(frozen=True)
class ReplayCheck:
    """Result of :func:`replay_check`."""

    steps: int  # control steps replayed
    compared: int  # steps with a recorded command to compare with
    unanswered: int  # recorded steps the recorded controller did not answer
    speed: Difference  # m/s
    yaw_rate: Difference  # rad/s
    steering: Difference  # rad (where both speeds are non-zero)
    tolerance: float
    replayed: np.ndarray  # (compared, 2) [v, w] of the core
    recorded: np.ndarray  # (compared, 2) [v, w] from the bag (of an Ackermann command's [v, alpha])
    times: np.ndarray  # (compared,) s
    inexact: str = ""  # why this bag cannot be replayed exactly ("" when it can)
    # Recorded parameter changes the replayed path updates applied otherwise (one line each).
    records_differ: tuple[str, ...] = ()

    @property
    def largest(self) -> float:
        """The largest of all differences."""
        return max(self.speed.value, self.yaw_rate.value, self.steering.value)

    @property
    def passed(self) -> bool:
        """Whether every difference is within the tolerance and each change applied as recorded."""
        return self.compared > 0 and self.largest <= self.tolerance and not self.records_differ


def _fix(sample: OdometrySample) -> Fix:
    return Fix(sample.stamp_ns, sample.frame_id, sample.child_frame_id, sample.state,
               tuple(float(v) for v in sample.twist))


class _Replay:
    """The recorded run's events fed to the classes the controller node feeds.

    Paths and parameter changes go through :class:`PathUpdates` (with builds that finish at
    once), odometry through its :class:`ControlLoop`. The parameter records the path updates
    answer are compared with the recorded ones: a change that took effect with another path,
    or not at once, is a difference (:attr:`differences`).
    """

    def __init__(self, run: RecordedRun, values: Mapping[str, Any]) -> None:
        self.run, self.values = run, values
        self.loop = ControlLoop(values, initial_command=run.initial_command())
        self.updates: PathUpdates[PathSample] = PathUpdates(self.loop, ImmediateBuilds())
        self.differences: list[str] = []

    def receive_path(self, path: PathSample, now_ns: int) -> None:
        """The path as the controller took it (or the reference robot an offline run tracked)."""
        if self.run.tracked_reference_robot:
            self.loop.track(reference_of(self.run, self.values, path, tracked=True),
                            path.frame_id)
            return
        values = self.loop.values
        self.updates.path_arrived(path, False, values)
        self.updates.take_ready(values, now_ns)

    def parameters_applied(self, record: StepRecord, path: PathSample | None) -> None:
        """A recorded change, applied with ``path`` (the one it names, when another)."""
        changes = json.loads(record.parameters)
        if self.run.tracked_reference_robot:  # an offline run's reference robot: no path built
            self.loop.set_parameters({**self.loop.values, **changes})
            return
        old = self.loop.values
        if path is not None:  # it arrived with the old values, the change came while it built
            self.updates.path_arrived(path, False, old)
        values = {**old, **changes}
        answer = self.updates.parameters_changed(changes, values, record.now_ns)
        answer.extend(self.updates.take_ready(values, record.now_ns))
        applied = [r for r in answer.records if r.event == PARAMETERS]
        if [(r.path_stamp_ns, json.loads(r.parameters)) for r in applied] != [
                (record.path_stamp_ns, changes)]:
            self.differences.append(
                f"the change {record.parameters} at {record.now_ns * 1e-9:.3f} s took effect "
                f"with path {record.path_stamp_ns}; replayed: " + (", ".join(
                    f"{r.parameters} with path {r.path_stamp_ns}" for r in applied)
                    or "not yet applied"))


def _from_log_order(run: RecordedRun, replay: _Replay
                    ) -> Iterator[tuple[Fix, np.ndarray | None]]:
    """Each step's odometry and the loop's command, fed in the bag's log-time order.

    For bags without the controller's step records: exact for lockstep runs, where the
    controller answers every odometry before the next one is sent.
    """
    events: list[tuple[int, int, Any]] = []
    answered = [s.log_time_ns for s in run.odometry if s.stamp_ns in run.commands]
    for order, path in enumerate(run.paths):
        received = path.log_time_ns
        if order == 0 and answered and received > answered[0]:
            received = -1  # the recorder heard the path late; the controller had it first
        events.append((received, 0, (order, path)))
    for order, sample in enumerate(run.odometry):
        events.append((sample.log_time_ns, 1, (order, sample)))
    events.sort(key=lambda e: (e[0], e[1], e[2][0]))  # a path first when received together
    for received, kind, (_, item) in events:
        if kind == 0:
            replay.receive_path(item, max(received, 0))
            continue
        fix = _fix(item)
        decision = replay.loop.receive_odometry(fix, fix.time)
        if not decision.repeated:  # a re-sent odometry: the controller re-sent its answer
            yield fix, decision.command


def _from_step_records(run: RecordedRun, replay: _Replay
                       ) -> Iterator[tuple[Fix, np.ndarray | None]]:
    """Each step as the controller's records say it decided: its odometry, clock and path.

    Exact for any run, realtime included, whatever the recorder dropped or reordered.
    """
    first_record = next((r.fix.stamp_ns for r in run.step_records if r.fix is not None), None)
    if first_record is not None and run.commands and min(run.commands) < first_record:
        raise BagError(
            f"bag {run.directory}: its controller step records begin "
            f"{(first_record - min(run.commands)) * 1e-9:.3g} s after the first command (the "
            "recorder joined late): the run cannot be replayed from its start")
    paths: dict[int, PathSample] = {}
    for path in run.paths:
        paths.setdefault(path.stamp_ns, path)

    def named(stamp: int) -> PathSample:
        path = paths.get(stamp)
        if path is None:
            raise BagError(
                f"bag {run.directory} lacks the reference_path message stamped {stamp} ns that "
                "the controller tracked: record the path topic from before the controller gets "
                "a path")
        return path

    loop = replay.loop
    current: int | None = None
    for record in run.step_records:
        stamp = record.path_stamp_ns
        if record.event == PARAMETERS:  # recorded when it took effect, with the path it names
            if stamp is None or stamp == current:
                replay.parameters_applied(record, None)
            elif run.tracked_reference_robot:
                replay.receive_path(named(stamp), record.now_ns)
                replay.parameters_applied(record, None)
            else:
                replay.parameters_applied(record, named(stamp))
            current = current if stamp is None else stamp
            continue
        if stamp is not None and stamp != current:
            replay.receive_path(named(stamp), record.now_ns)
            current = stamp
        if record.event == UNREADABLE:
            loop.unreadable("replayed")  # a stop stamped with the clock: nothing to compare
        elif record.event == SILENCE:
            loop.silence_stop()
        elif record.event == SPEED_LIMIT:  # the limit as the controller took it, then
            loop.receive_speed_limit(record.speed_limit, record.percentage, record.now_ns)
        else:
            command = loop.receive_odometry(record.fix, record.now_ns * 1e-9).command
            if command is not None:  # none sent (no path yet): the record says so too
                yield record.fix, command


# The costmaps a run with use_costmap checked its plans against are not step records (a
# 200 x 200 grid at 2 Hz is 40 kB a message, as text in ~/steps several times that), and which
# of them a step saw depends on when each reached the controller: such a run is refused.
COSTMAP_NOT_REPLAYED = (
    "bag {directory}: the run checked its plans against a costmap (use_costmap), which its "
    "step records do not keep: it cannot be replay-checked exactly")


UNSTAMPED_NOT_REPLAYED = (
    "bag {directory}: its commands on {topic} are unstamped geometry_msgs/msg/Twist "
    "(command_type twist) and it has no controller step records with send times to tell "
    "which step sent each: record /controller/steps with the recorder, or use stamped "
    "commands (command_type twist_stamped, ackermann or both)")


def replay_check(run: RecordedRun, values: Mapping[str, Any], tolerance: float) -> ReplayCheck:
    """Replay ``run`` through the core with parameters ``values``; compare the commands.

    Driven by the controller's step records when the bag has them, else by log-time order.
    """
    if run.controller != "mpc":
        raise BagError(f"bag {run.directory}: its commands come from {run.controller}; "
                       "replay-check replays the MPC controller")
    if values["use_costmap"]:
        raise BagError(COSTMAP_NOT_REPLAYED.format(directory=run.directory))
    if run.command_pairing == "arrival":
        raise BagError(UNSTAMPED_NOT_REPLAYED.format(directory=run.directory,
                                                     topic=run.command_topic))
    replay = _Replay(run, values)
    wheelbase = replay.loop.settings.geometry.wheelbase
    steps_in = _from_step_records if run.step_records else _from_log_order
    replayed, stamps, times = [], [], []
    steps = unanswered = 0
    for fix, command in steps_in(run, replay):
        steps += 1
        if fix.stamp_ns not in run.commands:
            unanswered += 1
            continue
        if command is None:
            command = np.array([math.nan, math.nan])
        replayed.append(np.asarray(command, dtype=float))
        stamps.append(fix.stamp_ns)
        times.append(fix.time)
    replayed_inputs = np.array(replayed, dtype=float).reshape(-1, 2)
    if run.ackermann:  # as the topic carries them: AckermannDrive's fields are float32
        replayed_inputs = replayed_inputs.astype(np.float32).astype(float)
    replayed_array = np.array([command_twist(c, wheelbase) for c in replayed_inputs],
                              dtype=float).reshape(-1, 2)
    recorded_array = run.command_twists(stamps, wheelbase)
    times_array = np.array(times, dtype=float)
    difference = np.abs(replayed_array - recorded_array)
    difference[~np.isfinite(difference)] = math.inf  # an expected command was not produced

    def largest(column: np.ndarray) -> Difference:
        if column.size == 0:
            return Difference(0.0, math.nan)
        index = int(np.argmax(column))
        return Difference(float(column[index]), float(times_array[index]))

    moving = (np.abs(replayed_array[:, 0]) >= STANDSTILL_SPEED) & (
        np.abs(recorded_array[:, 0]) >= STANDSTILL_SPEED
    )
    steering_difference = np.zeros(len(times_array))
    if run.ackermann:  # the recorded steering angle itself, at standstill too
        steering_difference = np.abs(replayed_inputs[:, 1]
                                     - run.command_inputs(stamps, wheelbase)[:, 1])
        steering_difference[~np.isfinite(steering_difference)] = math.inf
    elif np.any(moving):
        replayed_steering = np.arctan(replayed_array[moving, 1] * wheelbase
                                      / replayed_array[moving, 0])
        recorded_steering = np.arctan(recorded_array[moving, 1] * wheelbase
                                      / recorded_array[moving, 0])
        steering_difference[moving] = np.abs(replayed_steering - recorded_steering)
    return ReplayCheck(
        steps=steps,
        compared=len(times_array),
        unanswered=unanswered,
        speed=largest(difference[:, 0]),
        yaw_rate=largest(difference[:, 1]),
        steering=largest(steering_difference),
        tolerance=tolerance,
        replayed=replayed_array,
        recorded=recorded_array,
        times=times_array,
        inexact=inexact_reason(run),
        records_differ=tuple(replay.differences),
    )


def inexact_reason(run: RecordedRun) -> str:
    """Why ``run`` cannot be replayed exactly, or "": a realtime bag without step records."""
    if run.step_records or not run.realtime:
        return ""
    return (f"bag {run.directory} is of a realtime run (its odometry is stamped with wall-clock "
            f"time) and has no {STEPS_TOPIC} messages, so it cannot be replayed exactly: when "
            "each message reached the controller is only in its step records; record "
            f"{STEPS_TOPIC} with the run's topics")
