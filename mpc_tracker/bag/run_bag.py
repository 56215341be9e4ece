# SPDX-License-Identifier: Apache-2.0
"""The bag of a run: which topics a run has, and an offline run written as those messages.

A ROS run in the root namespace, with nodes named ``controller`` and ``simulator``, has the
topics of :data:`RUN_TOPICS` (names, types and QoS from :mod:`mpc_tracker.topics`). The offline
``simulate`` writes the same topics with the same types, QoS and CDR encoding, so every tool
that reads bags treats offline and ROS runs alike.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker import topics
from mpc_tracker.bag import BagError, BagMetadata, BagWriter
from mpc_tracker.bag.messages import BAG_MESSAGES, serialize
from mpc_tracker.bag.metadata import qos_from_spec
from mpc_tracker.control.loop import STATUS_LEVELS
from mpc_tracker.control.tracker import step_values
from mpc_tracker.messages import Status, to_nanoseconds
from mpc_tracker.topics import TopicSpec

CONTROLLER_NODE = "controller"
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


RUN_TOPICS: tuple[RunTopic, ...] = (
    RunTopic(topics.CLOCK, SIMULATOR_NODE),
    RunTopic(topics.REFERENCE_PATH, "path_publisher"),
    RunTopic(topics.ODOMETRY, SIMULATOR_NODE),
    RunTopic(topics.GROUND_TRUTH, SIMULATOR_NODE),
    RunTopic(topics.COMMAND_VELOCITY, CONTROLLER_NODE),
    RunTopic(topics.PREDICTED_PATH, CONTROLLER_NODE),
    RunTopic(topics.REFERENCE_HORIZON, CONTROLLER_NODE),
    RunTopic(topics.DIAGNOSTICS, CONTROLLER_NODE),
    RunTopic(topics.STEPS, CONTROLLER_NODE),
)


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


@dataclass(frozen=True)
class RunRecording:
    """An offline run and what a ROS run would also have published about it."""

    log: Any  # SimulationLog
    settings: Any  # MpcSettings
    path_poses: np.ndarray  # (K, 3) reference path as path_publisher publishes it
    path_stamps: np.ndarray | None  # (K,) s, for a timed trajectory
    initial_motion: np.ndarray  # [v, alpha] the vehicle applies at t = 0
    frame_id: str = FRAME_ID
    diagnostics_period: float = DIAGNOSTICS_PERIOD


def _odometry(stamp: int, state: np.ndarray, motion: np.ndarray, geometry: Any, frame: str
              ) -> bytes:
    return serialize(BAG_MESSAGES.antenna_odometry(stamp, frame, topics.ANTENNA_FRAME, state,
                                                   motion, geometry))


def _plan_path(stamp: int, start: float, states: np.ndarray, dt: float, frame: str) -> bytes:
    pose_stamps = [to_nanoseconds(start + dt * k) for k in range(len(states))]
    return serialize(BAG_MESSAGES.path(stamp, frame, states, pose_stamps))


def run_messages(recording: RunRecording, namespace: str = "/") -> Iterator[tuple[str, int, bytes]]:
    """``(topic, log time ns, CDR bytes)`` in the order a lockstep ROS run publishes them."""
    names = {topic.spec: topic.name(namespace) for topic in RUN_TOPICS}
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
        yield names[topics.ODOMETRY], stamp, _odometry(stamp, measured, motion, geometry, frame)
        yield names[topics.GROUND_TRUTH], stamp, _odometry(
            stamp, np.asarray(log.states[k], dtype=float), motion, geometry, frame
        )
        yield names[topics.COMMAND_VELOCITY], stamp, serialize(
            BAG_MESSAGES.command(stamp, topics.ANTENNA_FRAME, step.command, geometry.wheelbase)
        )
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
        for topic in RUN_TOPICS:
            writer.add_topic(topic.name(), topic.spec.message_type,
                             [qos_from_spec(topic.spec.qos)])
        for name, stamp, data in run_messages(recording):
            writer.write(name, stamp, data)
        return writer.metadata()


def study_path(run: Any, geometry: Any, duration: float, sample_time: float = 0.1
               ) -> tuple[np.ndarray, np.ndarray]:
    """A study run's reference robot as path_publisher publishes it: states and times."""
    times = sample_time * np.arange(int(round(duration / sample_time)) + 1)
    return run.reference(geometry).state_at(times), times


def reference_robot_data(scenario: Any) -> str:
    """Custom data naming a study run's reference robot (``REFERENCE_KEY``)."""
    return json.dumps({
        "kind": "reference_robot",
        "initial_state": list(scenario.reference_initial_state),
        "control": list(scenario.reference_input),
    })


def _parameters_data(values: Mapping[str, Any], **used: Any) -> str:
    return json.dumps({**dict(values), **used}, sort_keys=True)


def offline_recording(run: Any, values: Mapping[str, Any], plant_options: Any = None
                      ) -> tuple[RunRecording, dict[str, str]]:
    """The recording and custom data of a finished ``simulate`` run (study run or track).

    Records what the offline controller actually did: the study runs track their reference
    robot with the delay compensation and filter their values give; a track run's MPC
    compensates the plant's actuation delay; both start their rate limits from a known command.
    """
    from mpc_tracker.sim.experiment import OfflineRun
    from mpc_tracker.sim.scenarios import STUDY_RUNS, track

    settings = run.settings if isinstance(run, OfflineRun) else None
    if isinstance(run, OfflineRun):
        scenario = STUDY_RUNS[run.scenario]
        horizon = settings.horizon_steps * settings.step_time
        duration = float(run.log.times[-1]) + settings.step_time
        poses, stamps = study_path(scenario, settings.geometry, duration + horizon + 1.0)
        start = np.array(scenario.reference_input, dtype=float)
        recording = RunRecording(run.log, settings, poses, stamps, start)
        custom = {
            PARAMETERS_KEY: _parameters_data(
                values, delay_compensation=run.delay_compensation,
                measurement_filter_time=run.measurement_filter_time),
            REFERENCE_KEY: reference_robot_data(scenario),
            TRACKED_KEY: "reference",
        }
    else:
        from mpc_tracker.control.mpc import MpcSettings

        settings = MpcSettings.from_parameters(run.values)
        reference = run.reference
        start_state = np.array([*reference.path.xy[0], reference.heading.heading[0]])
        # As run_track starts: at rest on the path, wheels at the path's first steering.
        steering = float(reference.horizon(0.0, start_state, 1, settings.step_time)
                         .inputs[0, 1])
        start = np.array([0.0, steering])
        recording = RunRecording(run.log, settings, track(run.track).poses, None, start)
        delay = 0.0 if plant_options is None else float(plant_options.actuation_delay)
        custom = {PARAMETERS_KEY: _parameters_data(run.values, delay_compensation=delay),
                  CONTROLLER_KEY: run.controller}
    custom[INITIAL_COMMAND_KEY] = json.dumps([float(v) for v in start])
    return recording, custom


def written_by_simulate(path: Path) -> bool:
    """Whether ``path`` is a complete bag that ``simulate`` wrote."""
    from mpc_tracker.bag.metadata import read_metadata_file

    try:
        return (read_metadata_file(path).custom_data or {}).get(SOURCE_KEY) == "simulate"
    except BagError:
        return False


def write_offline_bag(path: str | Path, run: Any, values: Mapping[str, Any],
                      plant_options: Any = None, compression: str = "zstd") -> BagMetadata:
    """Write the bag of a ``simulate`` run (``DIR/bag``); see :func:`offline_recording`.

    A bag that an earlier ``simulate`` left at ``path`` is replaced (the new one is complete
    before the old one goes); any other existing path is an error, as for every bag.
    """
    import shutil

    from mpc_tracker.bag.metadata import read_metadata_file

    path = Path(path)
    recording, custom = offline_recording(run, values, plant_options)
    if not (path.exists() and written_by_simulate(path)):
        return write_run_bag(path, recording, custom, compression)
    staging = path.with_name(f".{path.name}.new")
    if staging.exists():
        shutil.rmtree(staging)
    write_run_bag(staging, recording, custom, compression, storage_file=f"{path.name}_0.mcap")
    retired = path.with_name(f".{path.name}.old")
    if retired.exists():
        shutil.rmtree(retired)
    path.rename(retired)
    staging.rename(path)
    shutil.rmtree(retired)
    return read_metadata_file(path)
