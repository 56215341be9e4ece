# SPDX-License-Identifier: Apache-2.0
"""The bag of an offline run (``simulate``, ``compare``'s bags): what it did, as the nodes record.

An offline run knows its scenario, its settings and the command it started from; this module
turns that into a :class:`~mpc_tracker.bag.run_bag.RunRecording` and writes it with
:func:`~mpc_tracker.bag.run_bag.write_run_bag`, so the bag layer needs nothing of ``sim``.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.bag import BagMetadata
from mpc_tracker.bag.metadata import read_metadata_file
from mpc_tracker.bag.run_bag import (
    CONTROLLER_KEY,
    INITIAL_COMMAND_KEY,
    PARAMETERS_KEY,
    REFERENCE_KEY,
    TRACKED_KEY,
    RunRecording,
    reference_robot_data,
    study_path,
    write_run_bag,
    written_by_simulate,
)
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.sim.experiment import OfflineRun
from mpc_tracker.sim.manoeuvres import ManoeuvreRun
from mpc_tracker.sim.scenarios import STUDY_RUNS, track


def _parameters_data(values: Mapping[str, Any], **used: Any) -> str:
    return json.dumps({**dict(values), **used}, sort_keys=True)


def offline_recording(run: Any, values: Mapping[str, Any], plant_options: Any = None,
                      sensor_twist: bool = False) -> tuple[RunRecording, dict[str, str]]:
    """The recording and custom data of a finished ``simulate`` run (study run, track, manoeuvre).

    Records what the offline controller actually did: the study runs track their reference
    robot with the delay compensation and filter their values give; a track run's MPC
    the delay it was told (the plant's, unless run with ``compensate_delay`` false); both
    start their rate limits from a known command. With ``sensor_twist`` the odometry carries
    the twist the plant's sensors measured (the run must have logged one every step,
    ``run_track(..., record_twist=True)``), else that of the motion applied at the wheels.

    Raises:
        ValueError: ``sensor_twist`` for a run that did not log a twist every step.
    """
    twists = None
    if sensor_twist:
        twists = np.asarray(run.log.twists, dtype=float)
        if twists.shape != (len(run.log.steps), 2):
            raise ValueError(f"the run logged {len(twists)} twists for {len(run.log.steps)} "
                             "steps: run it with record_twist")
    settings = run.settings if isinstance(run, OfflineRun) else None
    if isinstance(run, ManoeuvreRun):
        settings = MpcSettings.from_parameters(run.values)
        start = np.asarray(run.initial_command, dtype=float)
        recording = RunRecording(run.log, settings, run.poses, None, start,
                                 command_type=str(run.values["command_type"]),
                                 sensor_twists=twists)
        custom = {PARAMETERS_KEY: _parameters_data(run.values),
                  CONTROLLER_KEY: run.controller}
    elif isinstance(run, OfflineRun):
        scenario = STUDY_RUNS[run.scenario]
        horizon = settings.horizon_steps * settings.step_time
        duration = float(run.log.times[-1]) + settings.step_time
        poses, stamps = study_path(scenario, settings.geometry, duration + horizon + 1.0)
        start = np.array(scenario.reference_input, dtype=float)
        recording = RunRecording(run.log, settings, poses, stamps, start,
                                 command_type=str(values["command_type"]),
                                 sensor_twists=twists)
        custom = {
            PARAMETERS_KEY: _parameters_data(
                values, delay_compensation=run.delay_compensation,
                measurement_filter_time=run.measurement_filter_time),
            REFERENCE_KEY: reference_robot_data(scenario),
            TRACKED_KEY: "reference",
        }
    else:
        settings = MpcSettings.from_parameters(run.values)
        reference = run.reference
        start_state = np.array([*reference.path.xy[0], reference.heading.heading[0]])
        # As run_track starts: at rest on the path, wheels at the path's first steering.
        steering = float(reference.horizon(0.0, start_state, 1, settings.step_time)
                         .inputs[0, 1])
        start = np.array([0.0, steering])
        recording = RunRecording(run.log, settings, track(run.track).poses, None, start,
                                 command_type=str(run.values["command_type"]),
                                 sensor_twists=twists)
        delay = 0.0 if plant_options is None else float(plant_options.actuation_delay)
        if getattr(run, "delay_compensation", None) is not None:
            delay = float(run.delay_compensation)
        custom = {PARAMETERS_KEY: _parameters_data(run.values, delay_compensation=delay),
                  CONTROLLER_KEY: run.controller}
    custom[INITIAL_COMMAND_KEY] = json.dumps([float(v) for v in start])
    return recording, custom



def write_offline_bag(path: str | Path, run: Any, values: Mapping[str, Any],
                      plant_options: Any = None, compression: str = "zstd",
                      sensor_twist: bool = False) -> BagMetadata:
    """Write the bag of a ``simulate`` run (``DIR/bag``); see :func:`offline_recording`.

    A bag that an earlier ``simulate`` left at ``path`` is replaced (the new one is complete
    before the old one goes); any other existing path is an error, as for every bag.
    """
    path = Path(path)
    recording, custom = offline_recording(run, values, plant_options, sensor_twist)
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
