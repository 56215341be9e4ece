# SPDX-License-Identifier: Apache-2.0
"""Regression against a recorded run: the controller's control loop fed the bag's inputs.

Each odometry of the bag goes, in log-time order with the paths received before it, through
:class:`~mpc_tracker.control.loop.ControlLoop`, the class that makes the controller node's
decisions; an offline run's loop starts its rate limits from the command the bag says it
started from. The resulting commands are compared with the recorded ones (same stamp) as the
topic carries them, speed ``linear.x`` and yaw rate ``angular.z``, and as steering angle where
the speed is not zero.

The odometry's age is taken against its own stamp: a run that stopped for old odometry shows
up as a difference. The controller never commands without a path, so a first path logged
after the first command reached the recorder late (it discovered the path publisher after the
controller did): it counts from the start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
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
from mpc_tracker.control.loop import ControlLoop, Fix
from mpc_tracker.messages import STANDSTILL_SPEED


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
    recorded: np.ndarray  # (compared, 2) [v, w] from the bag
    times: np.ndarray  # (compared,) s

    @property
    def largest(self) -> float:
        """The largest of all differences."""
        return max(self.speed.value, self.yaw_rate.value, self.steering.value)

    @property
    def passed(self) -> bool:
        """Whether every difference is within the tolerance."""
        return self.compared > 0 and self.largest <= self.tolerance


def _fix(sample: OdometrySample) -> Fix:
    return Fix(sample.stamp_ns, sample.frame_id, sample.child_frame_id, sample.state,
               tuple(float(v) for v in sample.twist))


def _loop_for(run: RecordedRun, values: Mapping[str, Any]) -> ControlLoop:
    """The control loop as the recorded controller ran it (an offline run's start command)."""
    return ControlLoop(values, initial_command=run.initial_command())


def _receive_path(loop: ControlLoop, run: RecordedRun, values: Mapping[str, Any],
                  path: PathSample) -> None:
    """The path as the controller took it (or the reference robot an offline run tracked)."""
    if run.tracked_reference_robot:
        loop.track(reference_of(run, values, path, tracked=True), path.frame_id)
    else:
        loop.receive_path(path.poses, path.stamps, path.frame_id)


def replay_check(run: RecordedRun, values: Mapping[str, Any], tolerance: float) -> ReplayCheck:
    """Replay ``run`` through the core with parameters ``values``; compare the commands."""
    if run.controller != "mpc":
        raise BagError(f"bag {run.directory}: its commands come from {run.controller}; "
                       "replay-check replays the MPC controller")
    loop = _loop_for(run, values)
    wheelbase = loop.settings.geometry.wheelbase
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
    replayed, recorded, times = [], [], []
    steps = unanswered = 0
    for _, kind, (_, item) in events:
        if kind == 0:
            _receive_path(loop, run, values, item)
            continue
        fix = _fix(item)
        decision = loop.receive_odometry(fix, fix.time)
        if decision.repeated:
            continue  # a re-sent odometry: the controller re-sent its answer
        steps += 1
        command = decision.command
        target = run.commands.get(item.stamp_ns)
        if target is None:
            unanswered += 1
            continue
        if command is None:
            command = np.array([math.nan, math.nan])
        speed, steering = float(command[0]), float(command[1])
        replayed.append((speed, speed * math.tan(steering) / wheelbase))
        recorded.append(tuple(target))
        times.append(item.time)
    replayed_array = np.array(replayed, dtype=float).reshape(-1, 2)
    recorded_array = np.array(recorded, dtype=float).reshape(-1, 2)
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
    if np.any(moving):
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
    )
