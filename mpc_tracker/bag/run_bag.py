# SPDX-License-Identifier: Apache-2.0
"""The bag of a run: which topics a run has, and an offline run written as those messages.

A ROS run in the root namespace, with nodes named ``controller`` and ``simulator``, has the
topics of :data:`RUN_TOPICS` (names, types and QoS from :mod:`mpc_tracker.topics`), its commands
on the topics of its ``command_type`` (:func:`run_topics`: TwistStamped on cmd_vel, unstamped
Twist on cmd_vel, AckermannDriveStamped on ackermann_cmd, or TwistStamped and Ackermann). The
offline ``simulate`` writes the same topics with the same types, QoS and CDR encoding, so every
tool that reads bags treats offline and ROS runs alike; :func:`command_source` says which topic
of a bag holds its commands.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from mpc_tracker import topics
from mpc_tracker.bag import BagError, BagMetadata, BagWriter
from mpc_tracker.bag.metadata import qos_from_spec
from mpc_tracker.bag.serialization import BAG_MESSAGES, serialize
from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.control_loop import STATUS_LEVELS, planned_rates
from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.reference import ReferenceRobot
from mpc_tracker.control.tracking_step import TrackingStep, step_values
from mpc_tracker.control.vehicle_frame import antenna_frame_twist
from mpc_tracker.messages import Status, to_nanoseconds
from mpc_tracker.params import SCHEMA_BY_NAME
from mpc_tracker.topics import TopicSpec

CONTROLLER_NODE = "controller"
COMMAND_TYPES = SCHEMA_BY_NAME["command_type"].choices
SIMULATOR_NODE = "simulator"


def absolute_name(spec: TopicSpec, node: str, namespace: str = "/") -> str:
    """The full name of ``spec`` for node ``node`` in ``namespace`` (``~/x`` is private)."""
    base = namespace.rstrip("/")
    name = spec.name
    if name.startswith("/"):
        return name
    if name.startswith("~/"):
        return f"{base}/{node}/{name[2:]}"
    return f"{base}/{name}"


@dataclass(frozen=True)
class RunTopic:
    """A topic of a run: its spec and the node that publishes it."""

    spec: TopicSpec
    node: str

    def name(self, namespace: str = "/") -> str:
        """Full topic name in ``namespace``."""
        return absolute_name(self.spec, self.node, namespace)

    def relative_name(self) -> str:
        """The name relative to the namespace (``odom``, ``controller/predicted_path``)."""
        return absolute_name(self.spec, self.node, "/")[1:] if not self.spec.name.startswith(
            "/") else self.spec.name


TWIST_COMMANDS = RunTopic(topics.COMMAND_VELOCITY, CONTROLLER_NODE)
UNSTAMPED_TWIST_COMMANDS = RunTopic(topics.COMMAND_VELOCITY_UNSTAMPED, CONTROLLER_NODE)
ACKERMANN_COMMANDS = RunTopic(topics.ACKERMANN_COMMAND, CONTROLLER_NODE)
COMMAND_TOPICS = (TWIST_COMMANDS, UNSTAMPED_TWIST_COMMANDS, ACKERMANN_COMMANDS)

# The topics of a run with the default command_type (twist_stamped: TwistStamped on cmd_vel).
RUN_TOPICS: tuple[RunTopic, ...] = (
    RunTopic(topics.CLOCK, SIMULATOR_NODE),
    RunTopic(topics.REFERENCE_PATH, "path_publisher"),
    RunTopic(topics.ODOMETRY, SIMULATOR_NODE),
    RunTopic(topics.GROUND_TRUTH, SIMULATOR_NODE),
    TWIST_COMMANDS,
    RunTopic(topics.PREDICTED_PATH, CONTROLLER_NODE),
    RunTopic(topics.REFERENCE_HORIZON, CONTROLLER_NODE),
    RunTopic(topics.DIAGNOSTICS, CONTROLLER_NODE),
    RunTopic(topics.STEPS, CONTROLLER_NODE),
)
# Every topic name a run can have, whatever its command_type (cmd_vel with its stamped type;
# UNSTAMPED_TWIST_COMMANDS is the same name with geometry_msgs/msg/Twist).
ALL_RUN_TOPICS: tuple[RunTopic, ...] = (*RUN_TOPICS, ACKERMANN_COMMANDS)


def command_topics(command_type: str) -> tuple[RunTopic, ...]:
    """The command topics a controller with ``command_type`` publishes on (topics.command_specs)."""
    by_spec = {topic.spec: topic for topic in COMMAND_TOPICS}
    return tuple(by_spec[spec] for spec in topics.command_specs(command_type))


def run_topics(command_type: str) -> tuple[RunTopic, ...]:
    """The topics of a run whose controller has ``command_type`` (its commands for cmd_vel)."""
    commands = command_topics(command_type)
    return tuple(t for topic in RUN_TOPICS
                 for t in (commands if topic == TWIST_COMMANDS else (topic,)))


@dataclass(frozen=True)
class CommandSource:
    """The topic a bag's commands are read from, and why that one."""

    topic: RunTopic  # its type as recorded (cmd_vel: TwistStamped or unstamped Twist)
    name: str  # full name in the bag
    reason: str  # e.g. "command_type ackermann in the run's parameters"

    @property
    def ackermann(self) -> bool:
        """Whether the commands are AckermannDriveStamped (speed, steering angle)."""
        return self.topic == ACKERMANN_COMMANDS

    @property
    def stamped(self) -> bool:
        """Whether the commands have a header stamp (unstamped Twist: only a receive time)."""
        return self.topic != UNSTAMPED_TWIST_COMMANDS


def stored_command_type(custom_data: Mapping[str, str], where: str = "the bag") -> str | None:
    """The command_type in a bag's stored parameters (``PARAMETERS_KEY``), if it has one."""
    text = custom_data.get(PARAMETERS_KEY)
    if not text:
        return None
    try:
        stored = json.loads(text)
    except ValueError:
        raise BagError(f"{where}: custom_data {PARAMETERS_KEY} is not JSON") from None
    value = stored.get("command_type") if isinstance(stored, dict) else None
    return value if isinstance(value, str) else None


def _as_recorded(topic: RunTopic, name: str, present: Mapping[str, str], where: str
                 ) -> RunTopic:
    """``topic`` with the type ``name`` has in the bag; BagError for a type no run sends.

    cmd_vel's type is the bag's, not the stored command_type's: a bag from before
    twist_stamped existed stores ``twist`` for TwistStamped (docs/nav2.md, the migration).
    """
    recorded = present[name]
    for candidate in COMMAND_TOPICS:
        if candidate.spec.name == topic.spec.name and candidate.spec.message_type == recorded:
            return candidate
    expected = " or ".join(t.spec.message_type for t in COMMAND_TOPICS
                           if t.spec.name == topic.spec.name)
    raise BagError(f"{where}: {name} has type {recorded}, expected {expected}")


def command_source(custom_data: Mapping[str, str], present: Mapping[str, str],
                   namespace: str = "/", where: str = "the bag") -> CommandSource:
    """Which topic of a bag holds the run's commands; BagError if it has none of them.

    ``present``: the bag's topic names and their message types. The topic the run's stored
    parameters name (``command_type``; with ``both`` the Ackermann topic if recorded, as it
    carries the steering angle itself), else whichever of cmd_vel and ackermann_cmd the bag
    has (cmd_vel if both); cmd_vel as the type it was recorded with.
    """
    command_type = stored_command_type(custom_data, where)
    if command_type is not None:
        candidates = command_topics(command_type if command_type in COMMAND_TYPES
                                    else "twist_stamped")
        if command_type == "both":
            candidates = candidates[::-1]
        for topic in candidates:
            name = topic.name(namespace)
            if name in present:
                return CommandSource(_as_recorded(topic, name, present, where), name,
                                     f"command_type {command_type} in the run's parameters")
        names = " or ".join(t.name(namespace) for t in candidates)
        raise BagError(f"{where} has no {names} topic (namespace {namespace!r}), where the "
                       f"run's parameters (command_type {command_type}) send its commands: "
                       f"record {' or '.join(t.relative_name() for t in candidates)}")
    found = [t for t in (TWIST_COMMANDS, ACKERMANN_COMMANDS) if t.name(namespace) in present]
    if found:
        reason = ("the bag's only command topic" if len(found) == 1
                  else "of the bag's two command topics, no parameters say which")
        name = found[0].name(namespace)
        return CommandSource(_as_recorded(found[0], name, present, where), name, reason)
    raise BagError(f"{where} has no {TWIST_COMMANDS.name(namespace)} or "
                   f"{ACKERMANN_COMMANDS.name(namespace)} topic (namespace {namespace!r}): "
                   "not the bag of a run")


# -- an offline run as the messages of a ROS run -----------------------------------------
FRAME_ID = topics.MAP_FRAME
DIAGNOSTICS_NAME = f"/{CONTROLLER_NODE}: tracking"
HARDWARE_ID = "mpc_tracker"
DIAGNOSTICS_PERIOD = 0.1  # s, the controller's default diagnostics_period

# Custom data keys in metadata.yaml (strings; JSON values where structured).
PARAMETERS_KEY = "mpc_tracker.parameters"  # the parameter values the controller used
REFERENCE_KEY = "mpc_tracker.reference"  # the reference robot the run is judged against
TRACKED_KEY = "mpc_tracker.tracked"  # "reference": the controller tracked it, not the path
INITIAL_COMMAND_KEY = "mpc_tracker.initial_command"  # [v, alpha] the controller started from
CONTROLLER_KEY = "mpc_tracker.controller"  # "mpc" (default), or a baseline's name
SOURCE_KEY = "mpc_tracker.source"  # "simulate", or what recorded the bag


class RunLog(Protocol):
    """What a run's bag reads of an offline run's log: one row per control step.

    It is mpc_tracker.sim's SimulationLog, a layer above this one.
    """

    times: list[float]  # s
    states: list[FloatArray]  # true antenna states
    measured: list[FloatArray]
    applied: list[FloatArray]  # [v, alpha] at the wheels
    steps: list[TrackingStep]


class StudyScenario(Protocol):
    """What a run's bag reads of one of the study's runs (mpc_tracker.sim's StudyRun)."""

    @property
    def reference_initial_state(self) -> tuple[float, float, float]:
        """The reference robot's [x (m), y (m), phi (rad)] at t = 0."""

    @property
    def reference_input(self) -> tuple[float, float]:
        """The reference robot's constant [v (m/s), alpha (rad)]."""

    def reference(self, geometry: VehicleGeometry) -> ReferenceRobot:
        """The reference robot for the antenna ``geometry``."""


@dataclass(frozen=True)
class RunRecording:
    """An offline run and what a ROS run would also have published about it."""

    log: RunLog
    settings: MpcSettings
    path_poses: FloatArray  # (K, 3) reference path as path_publisher publishes it
    path_stamps: FloatArray | None  # (K,) s, for a timed trajectory
    initial_motion: FloatArray  # [v, alpha] the vehicle applies at t = 0
    command_type: str  # the controller's: which command topics (command_topics)
    frame_id: str = FRAME_ID
    diagnostics_period: float = DIAGNOSTICS_PERIOD
    # (N, 2) [wheel speed (m/s, rear axle), yaw rate (rad/s)] the plant's sensors measured at
    # each step: the odometry's twist, as the simulator node publishes it (noise, bias and the
    # body's own yaw rate). None: the twist of the motion applied at the wheels, noise-free.
    sensor_twists: FloatArray | None = None


def _odometry(stamp: int, state: FloatArray, motion: FloatArray, geometry: VehicleGeometry,
              frame: str) -> bytes:
    return serialize(BAG_MESSAGES.antenna_odometry(stamp, frame, topics.ANTENNA_FRAME, state,
                                                   motion, geometry))


def _plan_path(stamp: int, start: float, states: FloatArray, dt: float, frame: str) -> bytes:
    pose_stamps = [to_nanoseconds(start + dt * k) for k in range(len(states))]
    return serialize(BAG_MESSAGES.path(stamp, frame, states, pose_stamps))


def _planned_rates(step: TrackingStep, step_time: float) -> tuple[float, float, float]:
    """An AckermannDrive's rates of a step's command, as the controller node sends them."""
    mpc = step.mpc
    if mpc is None or mpc.status.is_fallback:
        return (0.0, 0.0, 0.0)
    return planned_rates(mpc.predicted_inputs, step_time)


def run_messages(recording: RunRecording, namespace: str = "/") -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log time ns, CDR bytes)`` in the order a lockstep ROS run publishes them."""
    names = {topic.spec: topic.name(namespace) for topic in ALL_RUN_TOPICS}
    commands = command_topics(recording.command_type)
    log, settings = recording.log, recording.settings
    geometry, dt, frame = settings.geometry, settings.step_time, recording.frame_id
    path_stamps = (None if recording.path_stamps is None
                   else [to_nanoseconds(float(t)) for t in recording.path_stamps])
    yield names[topics.REFERENCE_PATH], 0, serialize(
        BAG_MESSAGES.path(0, frame, recording.path_poses, path_stamps)
    )
    motion = np.asarray(recording.initial_motion, dtype=float)
    fallback_count = 0
    diagnostics_sent: int | None = None
    period_ns = recording.diagnostics_period * 1e9 - 1e3
    for k, step in enumerate(log.steps):
        time = float(log.times[k])
        stamp = to_nanoseconds(time)
        yield names[topics.CLOCK], stamp, serialize(BAG_MESSAGES.clock(stamp))
        measured = np.asarray(log.measured[k], dtype=float)
        if recording.sensor_twists is None:
            odometry = _odometry(stamp, measured, motion, geometry, frame)
        else:
            speed, yaw_rate = (float(v) for v in recording.sensor_twists[k])
            odometry = serialize(BAG_MESSAGES.odometry(
                stamp, frame, topics.ANTENNA_FRAME, (float(measured[0]), float(measured[1]),
                                                     float(measured[2])),
                antenna_frame_twist(speed, yaw_rate, geometry)))
        yield names[topics.ODOMETRY], stamp, odometry
        yield names[topics.GROUND_TRUTH], stamp, _odometry(
            stamp, np.asarray(log.states[k], dtype=float), motion, geometry, frame
        )
        if TWIST_COMMANDS in commands:
            yield names[topics.COMMAND_VELOCITY], stamp, serialize(BAG_MESSAGES.command(
                stamp, topics.ANTENNA_FRAME, step.command, geometry.wheelbase))
        if UNSTAMPED_TWIST_COMMANDS in commands:  # logged at its step's time, as it is sent
            yield names[topics.COMMAND_VELOCITY], stamp, serialize(
                BAG_MESSAGES.unstamped_command(step.command, geometry.wheelbase))
        if ACKERMANN_COMMANDS in commands:
            yield names[topics.ACKERMANN_COMMAND], stamp, serialize(BAG_MESSAGES.ackermann(
                stamp, topics.ANTENNA_FRAME, step.command, _planned_rates(step, dt)))
        if step.mpc is not None and np.all(np.isfinite(step.mpc.predicted_states)):
            yield names[topics.PREDICTED_PATH], stamp, _plan_path(
                stamp, time, step.mpc.predicted_states, dt, frame
            )
        if step.reference is not None:
            yield names[topics.REFERENCE_HORIZON], stamp, _plan_path(
                stamp, time, step.reference.states, dt, frame
            )
        if step.mpc is not None and step.mpc.status.is_fallback:
            fallback_count += 1
        if diagnostics_sent is None or stamp - diagnostics_sent >= period_ns:
            status = Status(STATUS_LEVELS.get(step.status, "warn"), DIAGNOSTICS_NAME,
                            step.message or "tracking", HARDWARE_ID,
                            step_values(step, measured, fallback_count))
            yield names[topics.DIAGNOSTICS], stamp, serialize(
                BAG_MESSAGES.diagnostics(stamp, [status])
            )
            diagnostics_sent = stamp
        motion = np.asarray(log.applied[k], dtype=float)


def write_run_bag(
    path: str | Path,
    recording: RunRecording,
    custom_data: Mapping[str, str] | None = None,
    compression: str = "none",
    storage_file: str | None = None,
) -> BagMetadata:
    """Write ``recording`` as a bag with the topics, types, QoS and CDR of a ROS run."""
    custom = {SOURCE_KEY: "simulate", **(custom_data or {})}
    with BagWriter(path, compression=compression, flush_period=None, custom_data=custom,
                   storage_file=storage_file) as writer:
        for topic in run_topics(recording.command_type):
            writer.add_topic(topic.name(), topic.spec.message_type,
                             [qos_from_spec(topic.spec.qos)])
        for name, stamp, data in run_messages(recording):
            writer.write(name, stamp, data)
        return writer.metadata()


def study_path(run: StudyScenario, geometry: VehicleGeometry, duration: float,
               sample_time: float = 0.1) -> tuple[FloatArray, FloatArray]:
    """A study run's reference robot as path_publisher publishes it: states and times."""
    times = sample_time * np.arange(int(round(duration / sample_time)) + 1, dtype=float)
    return run.reference(geometry).state_at(times), times


def reference_robot_data(scenario: StudyScenario) -> str:
    """Custom data naming a study run's reference robot (``REFERENCE_KEY``)."""
    return json.dumps({
        "kind": "reference_robot",
        "initial_state": list(scenario.reference_initial_state),
        "control": list(scenario.reference_input),
    })


def written_by_simulate(path: Path) -> bool:
    """Whether ``path`` is a complete bag that ``simulate`` wrote."""
    from mpc_tracker.bag.metadata import read_metadata_file

    try:
        return (read_metadata_file(path).custom_data or {}).get(SOURCE_KEY) == "simulate"
    except BagError:
        return False
