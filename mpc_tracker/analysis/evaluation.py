# SPDX-License-Identifier: Apache-2.0
"""A run read back from its bag: the controller's inputs and outputs, metrics, references.

Works on any bag with a run's topics (:data:`mpc_tracker.bag.run_bag.RUN_TOPICS`), recorded from
ROS or written by the offline ``simulate``, its commands TwistStamped or unstamped Twist on
cmd_vel or AckermannDriveStamped on ackermann_cmd (the topic the run's parameters name, else
the one the bag has: :func:`~mpc_tracker.bag.run_bag.command_source`). One control step is one
odometry message (the simulator re-sends a lockstep step's odometry while it waits; repeats
are one step) and the command stamped with its time. An unstamped Twist has no stamp: with
the controller's step records it answers the odometry of the first record sent after it (by
the send times our recorder keeps, one clock, the controller's: exact), else the newest
odometry logged before it (receive times: a command that reached the recorder after the next
odometry counts for that one). Metrics are
:func:`~mpc_tracker.analysis.metrics.tracking_metrics` on the true antenna states
(``simulator/ground_truth``, else the odometry) against a reference robot or a timed path, or
:func:`~mpc_tracker.analysis.metrics.path_metrics` (cross-track distance, goal) along a
geometric path.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker import topics
from mpc_tracker.analysis.metrics import (
    path_metrics,
    segment_errors,
    segmented_path_metrics,
    tracking_metrics,
)
from mpc_tracker.bag import BagError, BagReader
from mpc_tracker.bag.run_bag import (
    ALL_RUN_TOPICS,
    CONTROLLER_KEY,
    INITIAL_COMMAND_KEY,
    PARAMETERS_KEY,
    REFERENCE_KEY,
    TRACKED_KEY,
    command_source,
)
from mpc_tracker.control.goal_checks import GoalChecker
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.path_waypoints import PathError
from mpc_tracker.control.reference import PathReference, Reference, ReferenceRobot, path_reference
from mpc_tracker.control.reversing import SegmentedReference
from mpc_tracker.control.step_record import STATUS_NAME as STEP_RECORD_NAME
from mpc_tracker.control.step_record import StepRecord
from mpc_tracker.control.tracking_step import (
    segments_driven,
    settled_at_rest,
    stops_since,
)
from mpc_tracker.control.vehicle_frame import STANDSTILL_SPEED as STANDSTILL_SPEED  # replay_check's
from mpc_tracker.control.vehicle_frame import antenna_motion, steering_of
from mpc_tracker.messages import (
    ackermann_input,
    command_twist,
    diagnostic_values,
    path_arrays,
    planar_twist,
    pose_state,
    stamp_nanoseconds,
)
from mpc_tracker.params import ParameterError, resolve


@dataclass(frozen=True)
class OdometrySample:
    """One odometry message: antenna state and twist in the antenna frame."""

    log_time_ns: int
    stamp_ns: int
    frame_id: str
    child_frame_id: str
    state: np.ndarray  # (3,) [x, y, phi]; NaN where the message had NaN
    twist: np.ndarray  # (3,) [linear.x, linear.y, angular.z]

    @property
    def key(self) -> tuple:
        """What makes a re-sent odometry the same message (as the controller compares)."""
        return (self.stamp_ns, self.frame_id, float(self.state[0]), float(self.state[1]))

    @property
    def time(self) -> float:
        """Stamp in seconds, computed as the controller computes it (sec + 1e-9 nanosec)."""
        seconds, nanoseconds = divmod(self.stamp_ns, 1_000_000_000)
        return seconds + 1e-9 * nanoseconds


@dataclass(frozen=True)
class PathSample:
    """One reference_path message."""

    log_time_ns: int
    frame_id: str
    poses: np.ndarray  # (K, 3) [x, y, yaw or NaN]
    stamps: np.ndarray | None  # (K,) s when they strictly increase
    stamp_ns: int = 0  # the message's header stamp


@dataclass(frozen=True)
class DiagnosticsSample:
    """The controller's status in one /diagnostics message."""

    log_time_ns: int
    level: int
    message: str
    values: dict[str, str]


@dataclass
class RecordedRun:
    """What a run's bag holds about the control loop, in log-time order."""

    directory: Path
    custom_data: dict[str, str]
    odometry: list[OdometrySample] = field(default_factory=list)  # every message, repeats too
    ground_truth: dict[int, np.ndarray] = field(default_factory=dict)  # stamp ns -> state
    # stamp ns -> the first command as its topic carries it: [v, w] (linear.x, angular.z) of a
    # TwistStamped, or [v, alpha] (speed, steering_angle) of an AckermannDriveStamped
    commands: dict[int, np.ndarray] = field(default_factory=dict)
    paths: list[PathSample] = field(default_factory=list)
    diagnostics: list[DiagnosticsSample] = field(default_factory=list)
    step_records: list[StepRecord] = field(default_factory=list)  # the controller's ~/steps
    ackermann: bool = False  # whether ``commands`` are Ackermann [v, alpha]
    command_topic: str = ""  # the topic they came from, e.g. /cmd_vel
    # How commands were matched to their steps: "stamp" (their header), "send time" (an
    # unstamped Twist against the step records' send times: exact) or "arrival" (the odometry
    # logged before it: not exact)
    command_pairing: str = "stamp"

    @property
    def stamped_commands(self) -> bool:
        """Whether the commands carried their step's stamp (else: unstamped Twist)."""
        return self.command_pairing == "stamp"

    def steps(self) -> list[OdometrySample]:
        """The control steps: each distinct odometry once, in order."""
        seen: set[tuple] = set()
        unique = []
        for sample in self.odometry:
            if sample.key not in seen:
                seen.add(sample.key)
                unique.append(sample)
        return unique

    def answered_steps(self) -> list[OdometrySample]:
        """Steps the controller answered with a command."""
        return [s for s in self.steps() if s.stamp_ns in self.commands]

    def parameters(self, overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """The run's parameters (from the bag, else the defaults), then ``overrides``."""
        stored: dict[str, Any] = {}
        text = self.custom_data.get(PARAMETERS_KEY)
        if text:
            try:
                stored = json.loads(text)
            except ValueError:
                raise BagError(f"{self.directory}: custom_data {PARAMETERS_KEY} is not JSON"
                               ) from None
        from mpc_tracker.params import SCHEMA_BY_NAME

        merged = {k: v for k, v in stored.items() if k in SCHEMA_BY_NAME}
        merged.update(overrides or {})
        try:
            return resolve(merged)
        except ParameterError as error:
            raise BagError(f"{self.directory}: parameters: {error}") from None

    def command_inputs(self, stamps: list[int], wheelbase: float,
                       initial_steering: float = 0.0) -> np.ndarray:
        """[v, alpha] ``(K, 2)`` of the commands stamped ``stamps``.

        An Ackermann command carries both; a twist's steering is atan(w L / v), held from the
        command before at standstill (see :func:`steering_from_commands`).
        """
        commands = np.array([self.commands[stamp] for stamp in stamps], dtype=float)
        if self.ackermann:
            return commands.reshape(-1, 2)
        return steering_from_commands(commands, wheelbase, initial_steering)

    def command_twists(self, stamps: list[int], wheelbase: float) -> np.ndarray:
        """[v, w] ``(K, 2)`` (linear.x, angular.z) of the commands stamped ``stamps``."""
        commands = [self.commands[stamp] for stamp in stamps]
        if self.ackermann:
            commands = [command_twist(command, wheelbase) for command in commands]
        return np.array(commands, dtype=float).reshape(-1, 2)

    @property
    def realtime(self) -> bool:
        """Whether the odometry is stamped with wall-clock time (a realtime run or a robot).

        A lockstep run's simulated time starts at 0; no simulated time reaches 2001.
        """
        return bool(self.odometry) and self.odometry[0].stamp_ns >= WALL_CLOCK_NS

    def has_stored_parameters(self) -> bool:
        """Whether the bag says which parameters the run used."""
        return bool(self.custom_data.get(PARAMETERS_KEY))

    @property
    def controller(self) -> str:
        """Who commanded: "mpc" unless the bag names a baseline."""
        return self.custom_data.get(CONTROLLER_KEY, "mpc")

    @property
    def tracked_reference_robot(self) -> bool:
        """Whether the controller tracked the reference robot itself (offline study runs)."""
        return self.custom_data.get(TRACKED_KEY) == "reference"

    def initial_command(self) -> np.ndarray | None:
        """The command an offline controller started its rate limits from, if recorded."""
        text = self.custom_data.get(INITIAL_COMMAND_KEY)
        if not text:
            return None
        try:
            command = np.array(json.loads(text), dtype=float)
        except (ValueError, TypeError):
            command = np.array([])
        if command.shape != (2,) or not np.all(np.isfinite(command)):
            raise BagError(f"{self.directory}: custom_data {INITIAL_COMMAND_KEY} is malformed")
        return command

    def reference_robot(self, geometry: VehicleGeometry) -> ReferenceRobot | None:
        """The study run's reference robot, if the bag names one (the run is judged on it)."""
        text = self.custom_data.get(REFERENCE_KEY)
        if not text:
            return None
        try:
            spec = json.loads(text)
            if spec.get("kind") != "reference_robot":
                return None
            return ReferenceRobot(np.array(spec["initial_state"], dtype=float),
                                  np.array(spec["control"], dtype=float), geometry)
        except (ValueError, KeyError, TypeError, AttributeError):
            raise BagError(f"{self.directory}: custom_data {REFERENCE_KEY} is malformed"
                           ) from None


WALL_CLOCK_NS = 1_000_000_000 * 1_000_000_000  # 2001-09-09: stamps beyond are wall-clock time


def topic_names(namespace: str = "/") -> dict[str, str]:
    """Full names of the run's topics by their spec name (``odom`` -> ``/ns/odom``)."""
    return {topic.spec.name: topic.name(namespace) for topic in ALL_RUN_TOPICS}


def _path_sample(log_time: int, msg: Any) -> PathSample:
    poses, stamps = path_arrays(msg)  # as the controller reads it
    return PathSample(log_time, msg.header.frame_id, poses, stamps,
                      stamp_nanoseconds(msg.header.stamp))


def load_run(path: str | Path, namespace: str = "/") -> RecordedRun:
    """Read the control loop of a run from its bag; BagError without odometry or commands."""
    names = topic_names(namespace)
    with BagReader(path) as reader:
        run = RecordedRun(reader.directory, dict(reader.metadata.custom_data or {}))
        present = reader.topics
        odometry = names[topics.ODOMETRY.name]
        if odometry not in present:
            raise BagError(f"bag {reader.directory} has no {odometry} topic (namespace "
                           f"{namespace!r}): not the bag of a run")
        source = command_source(run.custom_data,
                                {name: info.message_type for name, info in present.items()},
                                namespace, f"bag {reader.directory}")
        run.ackermann, run.command_topic = source.ackermann, source.name
        run.command_pairing = "stamp" if source.stamped else "arrival"
        unstamped: list[tuple[int, int, np.ndarray]] = []  # (log, send time ns, [v, w])
        record_sends: list[tuple[int, int, StepRecord]] = []  # (log, send time ns, record)
        wanted = {
            odometry: "odometry",
            names[topics.GROUND_TRUTH.name]: "ground_truth",
            source.name: "command",
            names[topics.REFERENCE_PATH.name]: "path",
            names[topics.DIAGNOSTICS.name]: "diagnostics",
            names[topics.STEPS.name]: "steps",
        }
        for name in wanted:
            expected = source.topic.spec.message_type if name == source.name else next(
                t.spec.message_type for t in ALL_RUN_TOPICS if names[t.spec.name] == name)
            if name in present and present[name].message_type != expected:
                raise BagError(f"bag {reader.directory}: {name} has type "
                               f"{present[name].message_type}, expected {expected}")
        for message, msg in reader.decoded([n for n in wanted if n in present]):
            kind = wanted[message.topic]
            if kind in ("odometry", "ground_truth"):
                sample = OdometrySample(
                    message.log_time_ns, stamp_nanoseconds(msg.header.stamp),
                    msg.header.frame_id, msg.child_frame_id, pose_state(msg.pose.pose),
                    np.array(planar_twist(msg.twist.twist), dtype=float),
                )
                if kind == "odometry":
                    run.odometry.append(sample)
                else:
                    run.ground_truth.setdefault(sample.stamp_ns, sample.state)
            elif kind == "command":
                if run.ackermann:
                    command = ackermann_input(msg.drive)
                else:
                    speed, _, yaw_rate = planar_twist(msg.twist if run.stamped_commands
                                                      else msg)
                    command = np.array([speed, yaw_rate], dtype=float)
                if run.stamped_commands:
                    run.commands.setdefault(stamp_nanoseconds(msg.header.stamp), command)
                else:
                    unstamped.append((message.log_time_ns, message.publish_time_ns, command))
            elif kind == "path":
                run.paths.append(_path_sample(message.log_time_ns, msg))
            elif kind == "steps":
                for status in msg.status:
                    if status.name == STEP_RECORD_NAME:
                        try:
                            run.step_records.append(
                                StepRecord.from_values(diagnostic_values(status)))
                            record_sends.append((message.log_time_ns, message.publish_time_ns,
                                                 run.step_records[-1]))
                        except (KeyError, ValueError):
                            raise BagError(f"bag {run.directory}: a {message.topic} message "
                                           "is not a step record") from None
            else:
                for status in msg.status:
                    if status.name.endswith(": tracking"):
                        run.diagnostics.append(DiagnosticsSample(
                            message.log_time_ns, int(status.level), status.message,
                            diagnostic_values(status),
                        ))
    if not run.odometry:
        raise BagError(f"bag {run.directory} has no odometry messages")
    if unstamped and _send_times_known(unstamped, record_sends):
        run.commands.update(commands_by_send_time(record_sends, unstamped))
        run.command_pairing = "send time"
    else:
        run.commands.update(commands_by_arrival(
            run.odometry, [(log_time, command) for log_time, _, command in unstamped]))
    return run


def _send_times_known(commands: list[tuple[int, int, np.ndarray]],
                      records: list[tuple[int, int, StepRecord]]) -> bool:
    """Whether the bag has step records and the publishers' send times of them and the commands.

    A writer without send times puts the log time in their place (``simulate``, or a recorder
    without DDS source timestamps): then only the arrival is known.
    """
    return bool(records) and all(sent != logged for logged, sent, *_ in (*commands, *records))


def commands_by_send_time(records: list[tuple[int, int, StepRecord]],
                          commands: list[tuple[int, int, np.ndarray]]) -> dict[int, np.ndarray]:
    """Unstamped commands keyed by the stamp of the step that sent them, by send times.

    The controller sends a step's command, then its record (control.step_record), one thread,
    one clock: the command of an odometry record is the last one sent after the record before
    it and before it (a stop sent in between, for a cancelled goal, comes earlier). A record
    with none sent no command (no path yet).
    """
    sent = sorted((send, index) for index, (_, send, _) in enumerate(commands))
    send_times = np.array([send for send, _ in sent], dtype=np.int64)
    keyed: dict[int, np.ndarray] = {}
    previous = -1
    for _, send, record in sorted(records, key=lambda item: item[1]):
        first = int(np.searchsorted(send_times, previous, side="right"))
        last = int(np.searchsorted(send_times, send, side="right")) - 1
        previous = send
        if record.fix is not None and last >= first:
            keyed.setdefault(record.fix.stamp_ns, commands[sent[last][1]][2])
    return keyed


def commands_by_arrival(odometry: list[OdometrySample],
                        commands: list[tuple[int, np.ndarray]]) -> dict[int, np.ndarray]:
    """Unstamped commands ``(log time ns, command)`` keyed by the stamp of the step they answer.

    The step is the newest odometry logged at or before the command (a controller answers
    each odometry before the next); the first command after it counts, as a stamped
    command's first copy does. Commands logged before any odometry answer none.
    """
    log_times = np.array([sample.log_time_ns for sample in odometry], dtype=np.int64)
    keyed: dict[int, np.ndarray] = {}
    for log_time, command in commands:
        index = int(np.searchsorted(log_times, log_time, side="right")) - 1
        if index >= 0:
            keyed.setdefault(odometry[index].stamp_ns, command)
    return keyed


def steering_from_commands(twists: np.ndarray, wheelbase: float,
                           initial_steering: float = 0.0) -> np.ndarray:
    """[v, alpha] ``(K, 2)`` from [v, yaw rate] commands: alpha = atan(w L / v).

    At standstill the yaw rate says nothing; the steering is held from the command before
    (as the simulator holds it).
    """
    commands = np.empty((len(twists), 2))
    steering = initial_steering
    for k, (speed, yaw_rate) in enumerate(np.asarray(twists, dtype=float)):
        steering = steering_of(float(speed), float(yaw_rate), wheelbase, steering)
        commands[k] = (speed, steering)
    return commands


def reference_of(run: RecordedRun, values: Mapping[str, Any],
                 path: PathSample | None = None, tracked: bool = False) -> Reference:
    """The reference of a run: the bag's reference robot, else the (last) path.

    With ``tracked``, what the controller tracked: the path, unless the bag says the
    controller tracked the reference robot itself.
    """
    settings = MpcSettings.from_parameters(values)
    robot = run.reference_robot(settings.geometry)
    if robot is not None and (run.tracked_reference_robot or not tracked):
        return robot
    path = path or (run.paths[-1] if run.paths else None)
    if path is None:
        raise BagError(f"bag {run.directory} has no reference_path message")
    try:
        return path_reference(path.poses, path.stamps, values)
    except PathError as error:
        raise BagError(f"bag {run.directory}: its reference path is refused: {error}") from None


def _float(values: Mapping[str, str], key: str) -> float | None:
    try:
        return float(values[key])
    except (KeyError, ValueError):
        return None


@dataclass(frozen=True)
class TrackingSeries:
    """The answered steps of a run as arrays, with the reference they are judged against."""

    times: np.ndarray  # (K,) s
    states: np.ndarray  # (K, 3) true antenna states (ground truth, else odometry)
    commands: np.ndarray  # (K, 2) [v, alpha] sent
    reference: Reference
    reference_states: np.ndarray  # (K, 3)
    settings: MpcSettings
    # (K,) the direction segment tracked per step (all 0 on a path without cusps)
    segments: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))


def _progress_at(run: RecordedRun, steps: list[OdometrySample]) -> np.ndarray:
    """Path progress (m) the controller reported at each step (its latest diagnostics)."""
    return _reported_at(run, steps, "progress_m", math.nan)


def _reported_at(run: RecordedRun, steps: list[OdometrySample], key: str, missing: float
                 ) -> np.ndarray:
    """The value of diagnostics ``key`` the controller last reported before each step.

    Before its first report, the first; ``missing`` where no report has the key.
    """
    reports = [(d.log_time_ns, _float(d.values, key)) for d in run.diagnostics]
    reports = [(t, p) for t, p in reports if p is not None and math.isfinite(p)]
    if not reports:
        return np.full(len(steps), missing)
    times = np.array([t for t, _ in reports])
    values = np.array([p for _, p in reports])
    index = np.searchsorted(times, [s.log_time_ns for s in steps], side="right") - 1
    return np.where(index >= 0, values[np.maximum(index, 0)], values[0])


def tracking_series(run: RecordedRun, values: Mapping[str, Any]) -> TrackingSeries:
    """Arrays of the answered steps; BagError if the controller answered none.

    The reference states are the reference robot's or the timed path's at each step's time;
    on a geometric path, the path point the controller aimed at (its reported progress).
    """
    steps = run.answered_steps()
    if not steps:
        raise BagError(f"bag {run.directory}: no odometry was answered by a command")
    settings = MpcSettings.from_parameters(values)
    times = np.array([s.time for s in steps])
    states = np.array([run.ground_truth.get(s.stamp_ns, s.state) for s in steps])
    commands = run.command_inputs(
        [s.stamp_ns for s in steps], settings.geometry.wheelbase,
        initial_steering=_twist_steering(steps[0].twist, settings.geometry),
    )
    reference = reference_of(run, values)
    segments = np.zeros(len(steps), dtype=int)
    if isinstance(reference, SegmentedReference):
        observed = np.array([s.state for s in steps])
        segments = segments_driven(reference, times, observed,
                                   _known_speeds(run, steps, commands, values, settings),
                                   settings.horizon_steps, settings.step_time)
        progress = _progress_at(run, steps)
        reference_states = np.full((len(steps), 3), np.nan)
        for index in np.unique(segments):
            chosen = (segments == index) & np.isfinite(progress)
            reference_states[chosen] = reference.segments[index].states_along(progress[chosen])
    elif isinstance(reference, PathReference):
        progress = _progress_at(run, steps)
        if np.all(np.isfinite(progress)):
            reference_states = reference.states_along(progress)
        else:
            reference_states = reference.state_at(times)
    else:
        reference_states = reference.state_at(times)
    return TrackingSeries(times, states, commands, reference, reference_states, settings,
                          segments)


def _known_speeds(run: RecordedRun, steps: list[OdometrySample], commands: np.ndarray,
                  values: Mapping[str, Any], settings: MpcSettings) -> np.ndarray:
    """Rear-axle speed (m/s) the controller knew at each step (MpcTracker._speed_now's).

    The odometry's wheel speed when the controller takes its twist (``use_measured_twist``
    true, or auto on odometry that carries one), less the wheel-speed bias the controller
    reported last (diagnostics: 0 in bags from before it did; between two reports of a
    rate-limited /diagnostics the older one, and on a recorded robot's bag the report of a
    step before, the bias being learnt over seconds: a switch within a step of the
    controller's, exact in an offline bag whose diagnostics share the odometry's stamp), and zero
    where its stop commands had lasted long enough to settle
    (:func:`~mpc_tracker.control.tracking_step.settled_at_rest`); else the command sent the
    step before. Without a twist, a controller with an actuated model (speed_time_constant
    > 0) used its speed-loop estimate, which the bag does not hold: its cusp switches may
    then be found a step or so off.
    """
    previous = np.concatenate(([0.0], commands[:-1, 0]))
    twists = np.array([s.twist for s in steps])
    mode = str(values["use_measured_twist"])
    if not (mode == "true" or (mode == "auto" and np.any(twists[:, [0, 2]] != 0.0))):
        return previous
    wheel = np.array([antenna_motion(float(t[0]), float(t[2]), settings.geometry)[0]
                      for t in twists])
    wheel -= _reported_at(run, steps, "wheel_speed_bias_mps", 0.0)
    lag = float(values["speed_time_constant"])
    delay = float(values["delay_compensation"])
    stopped_since: float | None = None
    for k, step in enumerate(steps):
        if k > 0:  # the command of step k - 1 joins those sent before step k
            stopped_since = stops_since(stopped_since, steps[k - 1].time,
                                        float(commands[k - 1, 0]))
        if settled_at_rest(stopped_since, step.time, lag, delay):
            wheel[k] = 0.0
    return wheel


def goal_reached(run: RecordedRun, reference: Reference) -> bool:
    """Open path: the controller reported the goal. Closed path: one lap of progress."""
    if getattr(reference, "closed", False):
        progress = [p for d in run.diagnostics
                    if (p := _float(d.values, "progress_m")) is not None and math.isfinite(p)]
        return bool(progress) and max(progress) >= progress[0] + reference.path.length
    return any(d.values.get("status") == "goal_reached" for d in run.diagnostics)


def evaluate_run(run: RecordedRun, values: Mapping[str, Any]) -> dict[str, Any]:
    """The metrics of metrics.json, computed from the bag.

    Against a reference robot or a timed path:
    :func:`~mpc_tracker.analysis.metrics.tracking_metrics`.
    Along a geometric path: :func:`~mpc_tracker.analysis.metrics.path_metrics` (cross-track, goal);
    with cusps (``allow_reversing``) :func:`~mpc_tracker.analysis.metrics.segmented_path_metrics`,
    each command judged against the bounds of the segment the controller was on
    (:func:`~mpc_tracker.control.tracking_step.segments_driven`), with the cusp and goal errors.
    """
    series = tracking_series(run, values)
    settings = series.settings
    failures = max((int(v) for d in run.diagnostics
                    if (v := d.values.get("fallback_count", "")).isdigit()), default=0)
    compute_s = np.array([t for d in run.diagnostics
                          if (t := _float(d.values, "compute_time_ms")) is not None]) * 1e-3
    if isinstance(series.reference, SegmentedReference):
        goal = GoalChecker.for_path(run.paths[-1].poses, values)
        return segmented_path_metrics(series.reference, series.segments, series.states,
                                      series.commands, settings, goal,
                                      goal_reached(run, series.reference), failures, compute_s)
    if isinstance(series.reference, PathReference):
        return path_metrics(cross_track(series), series.commands, settings.input_lower,
                            settings.input_upper, goal_reached(run, series.reference),
                            failures, compute_s)
    return tracking_metrics(
        series.times, series.states, series.reference_states, series.commands,
        settings.input_lower, settings.input_upper, failures, compute_s,
    )


def cross_track(series: TrackingSeries) -> np.ndarray | None:
    """Distance (m) of the true antenna to the path, when the reference is a path.

    With cusps: to the segment tracked at each step.
    """
    if isinstance(series.reference, SegmentedReference):
        return segment_errors(series.reference, series.segments, series.states)
    measure = getattr(series.reference, "cross_track_distance", None)
    return None if measure is None else np.asarray(measure(series.states[:, :2]))


def _twist_steering(twist: np.ndarray, geometry: VehicleGeometry) -> float:
    """Steering angle of an odometry twist (antenna frame), 0 at standstill."""
    return float(antenna_motion(float(twist[0]), float(twist[2]), geometry)[1])
