# SPDX-License-Identifier: Apache-2.0
"""Regression against a recorded run: the controller core fed the bag's odometry and path.

Each odometry of the bag goes through the same decisions as the controller node, in log-time
order with the paths received before it: no command before a path; a stop (speed 0, steering
held) for odometry with NaN/Inf, a path in another frame or a refused path; otherwise the
tracker's step, its rate limits started from the first odometry's motion (or, for an offline
run, from the command the bag says it started from). The resulting
commands are compared with the recorded ones (same stamp) as the topic carries them, speed
``linear.x`` and yaw rate ``angular.z``, and as steering angle where the speed is not zero.

The node's check of odometry age against its clock has no offline counterpart; a run that
stopped for old odometry shows up as a difference. The controller never commands without a
path, so a first path logged after the first command reached the recorder late (it discovered
the path publisher after the controller did): it counts from the start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.analysis.evaluation import (
    STANDSTILL_SPEED,
    OdometrySample,
    PathSample,
    RecordedRun,
    reference_of,
)
from mpc_tracker.bag import BagError
from mpc_tracker.control.mpc import MpcSettings
from mpc_tracker.control.tracker import MpcTracker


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


def _motion(sample: OdometrySample, settings: MpcSettings) -> np.ndarray:
    """The input [v, alpha] the vehicle applies, from the odometry's twist (node logic)."""
    geometry = settings.geometry
    yaw_rate = float(sample.twist[2])
    speed = float(sample.twist[0]) + geometry.gps_offset_left * yaw_rate
    if abs(speed) < STANDSTILL_SPEED:
        return np.array([speed, 0.0])
    return np.array([speed, math.atan(yaw_rate * geometry.wheelbase / speed)])


class _ReplayedController:
    """The controller node's per-message decisions, without ROS."""

    def __init__(self, run: RecordedRun, values: Mapping[str, Any]) -> None:
        self.run = run
        self.values = values
        self.settings = MpcSettings.from_parameters(values)
        self.tracker = MpcTracker(self.settings, delay_compensation=values["delay_compensation"],
                                  measurement_filter_time=values["measurement_filter_time"])
        self.initial_command = run.initial_command()
        self.path: PathSample | None = None
        self.path_problem = ""
        self.started = False
        self.command = np.zeros(2)

    def on_path(self, path: PathSample) -> None:
        self.path = path
        try:
            self.tracker.set_reference(reference_of(self.run, self.values, path, tracked=True))
            self.path_problem = ""
        except BagError as error:
            self.path_problem = str(error)
            self.tracker.set_reference(None)

    def on_odometry(self, sample: OdometrySample) -> np.ndarray | None:
        """The command [v, alpha] for this odometry, or None when none is sent."""
        if self.path is None:
            return None
        refused = (
            not np.all(np.isfinite(sample.state))
            or self.path.frame_id != sample.frame_id
            or bool(self.path_problem)
        )
        if refused:
            self.command = np.array([0.0, self.command[1]])
            self.tracker.start_from(self.command)
            return self.command
        if not self.started:
            start = self.initial_command
            self.tracker.start_from(_motion(sample, self.settings) if start is None else start)
            self.started = True
        step = self.tracker.step(sample.time, sample.state)
        self.command = np.asarray(step.command, dtype=float)
        return self.command


def replay_check(run: RecordedRun, values: Mapping[str, Any], tolerance: float) -> ReplayCheck:
    """Replay ``run`` through the core with parameters ``values``; compare the commands."""
    if run.controller != "mpc":
        raise BagError(f"bag {run.directory}: its commands come from {run.controller}; "
                       "replay-check replays the MPC controller")
    controller = _ReplayedController(run, values)
    wheelbase = controller.settings.geometry.wheelbase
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
    seen: set[tuple] = set()
    replayed, recorded, times = [], [], []
    steps = unanswered = 0
    for _, kind, (_, item) in events:
        if kind == 0:
            controller.on_path(item)
            continue
        if item.key in seen:
            continue  # a re-sent odometry: the controller re-sends its answer
        seen.add(item.key)
        steps += 1
        command = controller.on_odometry(item)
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
