# SPDX-License-Identifier: Apache-2.0
"""The path_publisher node: publishes one reference path, latched (reliable, transient_local).

``scenario`` names a study run (its reference robot sampled every
``trajectory_sample_time`` seconds as a timed trajectory starting at
``trajectory_start_time``, or at the node's clock when that is 0), a track (a geometric
path; with ``track_speed`` > 0 a timed trajectory at that speed) or a manoeuvre with cusps
(its poses facing the vehicle's heading, for this node's vehicle parameters); ``path_file`` a CSV of
``x,y[,speed]`` rows instead. A parameter change publishes the new path; with
``republish_rate`` the path is published again at that rate, as a planner re-sends its plan.
"""

from __future__ import annotations

import numpy as np
from nav_msgs.msg import Path as PathMessage
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from mpc_tracker.control.reference import PathError
from mpc_tracker.messages import to_nanoseconds
from mpc_tracker.nodes.parameters import NodeParameters
from mpc_tracker.nodes.qos import ROS_MESSAGES, qos_profile
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.params import ParameterError
from mpc_tracker.sim.experiment import geometry_from
from mpc_tracker.sim.manoeuvres import MANOEUVRE_SCENARIOS, scenario_poses
from mpc_tracker.sim.scenarios import FILE_PREFIX, STUDY_RUNS, TRACKS, is_track, track
from mpc_tracker.topics import REFERENCE_PATH


def study_trajectory(name: str, values: dict) -> tuple[np.ndarray, np.ndarray]:
    """A study run's reference robot: states ``(K, 3)`` at times ``(K,)`` from 0 (s)."""
    run = STUDY_RUNS[name]
    duration = values["trajectory_duration"] or run.duration
    sample = values["trajectory_sample_time"]
    times = sample * np.arange(int(round(duration / sample)) + 1)
    return run.reference(geometry_from(values)).state_at(times), times


def timed_by_speed(poses: np.ndarray, speed: float) -> np.ndarray:
    """Times (s) from the start at which a constant antenna ``speed`` passes each pose."""
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    return np.concatenate(([0.0], np.cumsum(steps))) / speed


def path_poses(values: dict) -> tuple[np.ndarray, np.ndarray | None]:
    """Poses ``(K, 3)`` and, for a timed trajectory, times from its start (s).

    Raises:
        ParameterError: an unknown scenario, or a path file that cannot be used.
    """
    name = f"{FILE_PREFIX}{values['path_file']}" if values["path_file"] else values["scenario"]
    if name in STUDY_RUNS:
        return study_trajectory(name, values)
    if name in MANOEUVRE_SCENARIOS:
        try:
            return scenario_poses(name, values), None
        except PathError as error:
            raise ParameterError(str(error)) from None
    if not is_track(name):
        raise ParameterError(
            f"scenario {name!r} is not one of "
            f"{', '.join([*STUDY_RUNS, *TRACKS, *MANOEUVRE_SCENARIOS])} or {FILE_PREFIX}PATH.csv"
        )
    try:
        poses = track(name).poses  # a CSV's speed column has no place in a nav_msgs/Path
    except PathError as error:
        raise ParameterError(str(error)) from None
    speed = values["track_speed"]
    if speed > 0.0:
        kept = np.concatenate(([True], np.hypot(*np.diff(poses[:, :2], axis=0).T) > 0.0))
        poses = poses[kept]  # timed stamps must strictly increase: no repeated points
        return poses, timed_by_speed(poses, speed)
    return poses, None


class PathPublisher(Node):
    """Publishes the configured path once, latched, and again after a parameter change."""

    def __init__(self) -> None:
        super().__init__("path_publisher")
        self.parameters = NodeParameters(self, "path_publisher")
        self.publisher = self.create_publisher(
            PathMessage, REFERENCE_PATH.name, qos_profile(REFERENCE_PATH.qos)
        )
        self.path = path_poses(self.parameters.values)  # raises ParameterError: exit 2
        self.add_on_set_parameters_callback(self._check_new_path)
        self.create_timer(0.2, self._republish_on_change)
        self._trajectory_start: float | None = None  # s: a timed path keeps its stamps
        self._published = False  # logged once; a parameter change logs again
        rate = self.parameters.values["republish_rate"]
        if rate > 0.0:
            self.create_timer(1.0 / rate, self._publish)
        self._publish()

    def _check_new_path(self, parameters: list) -> SetParametersResult:
        """Refuse a scenario or file that gives no path (the schema checks ranges first)."""
        values = dict(self.parameters.values)
        values.update({p.name: p.value for p in parameters if p.name in values})
        try:
            path_poses(values)
        except ParameterError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _republish_on_change(self) -> None:
        if self.parameters.take_changes():
            self.path = path_poses(self.parameters.values)
            self._trajectory_start = None
            self._published = False
            self._publish()

    def _publish(self) -> None:
        values = self.parameters.values
        poses, times = self.path
        now = self.get_clock().now()
        stamps = None
        if times is not None:
            if self._trajectory_start is None:
                self._trajectory_start = (values["trajectory_start_time"]
                                          or now.nanoseconds * 1e-9)
            stamps = self._trajectory_start + times
        pose_nanoseconds = None if stamps is None else [to_nanoseconds(s) for s in stamps]
        self.publisher.publish(
            ROS_MESSAGES.path(now.nanoseconds, values["frame_id"], poses, pose_nanoseconds))
        kind = "timed trajectory" if stamps is not None else "path"
        source = values["path_file"] or values["scenario"]
        if self._published:
            return  # re-sent: said once
        self._published = True
        self.get_logger().info(
            f"published {source}: {kind} of {len(poses)} poses in frame '{values['frame_id']}'"
            + (f" from t = {stamps[0]:.3f} s to {stamps[-1]:.3f} s" if stamps is not None else "")
        )


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run mpc_tracker path_publisher``."""
    return run_node(PathPublisher, args)


if __name__ == "__main__":
    raise SystemExit(main())
