# SPDX-License-Identifier: Apache-2.0
"""Rigs of the tests that run the nodes: what several test_nodes_*.py modules start and watch.

Beside :mod:`ros_processes` (domains, processes, the probe; its fixtures are conftest's):

- :func:`ros_args`, :func:`study_start`, :func:`run_lockstep`, :func:`schema_values`: lockstep
  runs of path_publisher, controller and simulator (the installed ``config/params.yaml``);
- :func:`start_realtime`, :class:`Nav2Side`, :func:`nav2_side`: a realtime controller and
  simulator and the test process as Nav2's side of FollowPath; :func:`straight_path`,
  :func:`line_path` its goals;
- :class:`Drive`, :func:`cpu_seconds`, :func:`worker_of`: a controller driving a straight path
  while the probe times its commands, and the controller's child processes.

Nav2's and ackermann_msgs' types are imported where they are used: a module that needs them
calls :func:`skip_without_nav2` first, as it skipped itself before.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_path
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMessage
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_processes import (
    ProcessGroup,
    RosProbe,
    installed_executable,
    process_alive,
    ros_environment,
)

from mpc_tracker.messages import MessageBuilder, rclpy_types, stamp_nanoseconds
from mpc_tracker.nodes.path_builder import WORKER_NAME
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.nodes.run_log import read_ground_truth
from mpc_tracker.params import load_parameter_file, resolve, ros_value
from mpc_tracker.sim.scenarios import STUDY_RUNS
from mpc_tracker.topics import COMMAND_VELOCITY, ODOMETRY, REFERENCE_PATH

PARAMS = get_package_share_path("mpc_tracker") / "config" / "params.yaml"
MESSAGES = MessageBuilder(rclpy_types)

# -- lockstep runs -----------------------------------------------------------------------------
LOCKSTEP_RATE = 10.0  # Hz: one simulator step per MPC step, as the offline loop runs
LOCKSTEP_DURATION = 60.0  # s of simulated time
# s: the controller's watchdog runs on the steady clock, so on a loaded machine a lockstep step
# that stalls 0.5 s of wall time (the default) stops the robot and its ramp restarts, which
# these runs would take for a difference from the offline loop. The watchdog has its own tests.
LOCKSTEP_ODOM_TIMEOUT = 5.0


def ros_args(params_file: Path, overrides: dict[str, Any]) -> list[str]:
    """``--ros-args`` of a node: the parameter file, then each override as ``-p name:=value``."""
    args = ["--ros-args", "--params-file", str(params_file)]
    for name, value in overrides.items():
        args += ["-p", f"{name}:={ros_value(value)}"]
    return args


def study_start(name: str) -> dict[str, float]:
    """Simulator parameters that start the robot as the study run does (moving, steered)."""
    run = STUDY_RUNS[name]
    x, y, yaw = run.initial_state
    speed, steering = run.reference_input
    return {"initial_x": x, "initial_y": y, "initial_yaw": yaw, "initial_speed": speed,
            "initial_steering": steering}


def run_lockstep(
    domain_id: int, out: Path, simulator: dict, path: dict, duration: float = LOCKSTEP_DURATION
) -> dict:
    """One lockstep run; returns the ground-truth log and the simulator's wall time."""
    params = PARAMS
    env = ros_environment(domain_id)
    processes = ProcessGroup(out / "logs")
    log_file = out / "ground_truth.csv"
    try:
        processes.start("path_publisher", [installed_executable("path_publisher"),
                                           *ros_args(params, {"use_sim_time": True, **path})], env)
        processes.start("controller", [installed_executable("controller"),
                                       *ros_args(params, {"use_sim_time": True,
                                                          "odom_timeout": LOCKSTEP_ODOM_TIMEOUT})],
                       env)
        started = time.monotonic()
        simulator_process = processes.start("simulator", [
            installed_executable("simulator"),
            *ros_args(params, {"mode": "lockstep", "rate": LOCKSTEP_RATE, "stop_after": duration,
                               "ground_truth_log": str(log_file), **simulator}),
        ], env)
        code = simulator_process.wait(timeout=240)
        wall = time.monotonic() - started
        assert code == 0, processes.log("simulator")
        controller_log = processes.log("controller")
    finally:
        processes.stop_all()
    assert all(p.poll() is not None for p in processes.processes.values())
    return {"log": read_ground_truth(log_file), "wall_s": wall,
            "simulator_log": processes.log("simulator"), "controller_log": controller_log}


def schema_values() -> dict[str, Any]:
    """The controller's values as the installed params.yaml gives them."""
    return resolve(load_parameter_file(PARAMS, "controller"))



# -- realtime, the Nav2 side -------------------------------------------------------------------
DENSE = 0.005  # m between poses: a 30 m path has 6,001 (issue 20's 4,001-pose paths)


def skip_without_nav2() -> None:
    """Skip the calling module without Nav2's and ackermann_msgs' interfaces (not on PyPI)."""
    pytest.importorskip("ackermann_msgs.msg")
    pytest.importorskip("nav2_msgs.action")
    pytest.importorskip("nav2_msgs.msg")


def start_realtime(processes: ProcessGroup, env: dict, controller: dict | None = None,
                   simulator: dict | None = None,
                   controller_remaps: dict[str, str] | None = None) -> None:
    """Controller (both command types) and simulator (realtime, 50 Hz) with extra parameters.

    ``controller_remaps``: the controller's ``-r from:=to`` rules.
    """
    remaps = [arg for rule in (controller_remaps or {}).items()
              for arg in ("-r", ":=".join(rule))]
    processes.start("controller", [installed_executable("controller"), *ros_args(
        PARAMS, {"command_type": "both", **(controller or {})}), *remaps], env)
    processes.start("simulator", [installed_executable("simulator"), *ros_args(
        PARAMS, {"mode": "realtime", "rate": 50.0, **(simulator or {})})], env)


def straight_path(length: float) -> Any:
    """A nav_msgs/Path along x from 0 to ``length`` m, poses 0.5 m apart, no orientations."""
    xs = np.arange(0.0, length + 1e-9, 0.5)
    return MESSAGES.path(0, "map", np.column_stack([xs, np.zeros_like(xs), np.zeros_like(xs)]))


def line_path(x0: float, x1: float, y: float = 0.0, spacing: float = DENSE) -> Any:
    """A nav_msgs/Path along y = ``y`` from ``x0`` to ``x1`` m, dense by default (big goals)."""
    xs = np.arange(x0, x1 + 1e-9, spacing)
    return MESSAGES.path(0, "map", np.column_stack([xs, np.full_like(xs, y), np.zeros_like(xs)]))


# The controller's line when its odometry subscription matched a publisher.
CONTROLLER_HEARS_ODOMETRY = "odom: 1 publisher connected"


class Nav2Side:
    """An ActionClient of FollowPath plus the commands and odometry it can watch."""

    def __init__(self, probe: RosProbe, processes: ProcessGroup | None = None) -> None:
        """Ready once the action server answers and odometry flows.

        With ``processes`` (where the controller runs) also once the controller's own
        odometry subscription matched the simulator: DDS matches each pair of endpoints on
        its own, so the probe hearing odometry does not mean the controller does, and a goal
        sent before it does ends in CONTROLLER_TIMED_OUT after odom_timeout (a fresh-clone
        CI run under load failed so, 1 of 1017 tests).
        """
        from ackermann_msgs.msg import AckermannDriveStamped
        from nav2_msgs.action import FollowPath
        from rclpy.action import ActionClient

        self.probe = probe
        self.client = ActionClient(probe.node, FollowPath, "follow_path")
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.ackermann: list = probe.collect(AckermannDriveStamped, "ackermann_cmd", reliable)
        best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.odometry: list = probe.collect(Odometry, "odom", best_effort)
        probe.wait_for(lambda: self.client.wait_for_server(timeout_sec=0.1), 20.0,
                       "the follow_path action server")
        probe.wait_for(lambda: len(self.odometry) > 5, 20.0, "odometry")
        if processes is not None:
            probe.wait_for(lambda: CONTROLLER_HEARS_ODOMETRY in processes.log("controller"),
                           20.0, "the controller's odometry subscription matching")

    def send(self, path: Any) -> tuple[Any, list]:
        from nav2_msgs.action import FollowPath

        feedback: list = []
        goal = FollowPath.Goal(path=path, controller_id="FollowPath")
        future = self.probe.in_spin_thread(
            lambda: self.client.send_goal_async(goal, feedback_callback=feedback.append))
        self.probe.wait_for(future.done, 20.0, "goal acceptance")
        handle = future.result()
        assert handle.accepted
        return handle, feedback

    def result(self, handle: Any, timeout: float) -> Any:
        return self._request(handle.get_result_async, timeout, "the FollowPath result")

    def cancel(self, handle: Any) -> Any:
        return self._request(handle.cancel_goal_async, 10.0, "the cancel response")

    def _request(self, send: Any, timeout: float, what: str) -> Any:
        """A request of the action client, sent from the probe's spinning thread."""
        future = self.probe.in_spin_thread(send)
        self.probe.wait_for(future.done, timeout, what)
        return future.result()

    def speed(self) -> float:
        twist = self.odometry[-1].twist.twist
        return math.hypot(twist.linear.x, twist.linear.y)


@contextlib.contextmanager
def nav2_side(domain_id: int, processes: ProcessGroup, controller: dict | None = None,
              simulator: dict | None = None) -> Iterator[Nav2Side]:
    """Realtime controller and simulator started, and the Nav2 side watching them."""
    start_realtime(processes, ros_environment(domain_id), controller, simulator)
    probe = RosProbe(domain_id, "nav2_side")
    try:
        yield Nav2Side(probe, processes)
    finally:
        probe.close()


# -- a controller driving, its child processes -------------------------------------------------
DRIVE_RATE = 20.0  # Hz: odometry from the simulator
DEFAULT_ODOM_TIMEOUT = 0.5  # s, the default: a gap this long would stop the robot
DRIVE_LENGTH = 300.0  # m of straight path along x, from the simulator's start
DRIVING_WINDOW = 3.0  # s: the controller's CPU time per second of driving is measured over it


def line_poses(count: int, length: float = DRIVE_LENGTH) -> np.ndarray:
    """``count`` poses (K, 3) along x from 0 to ``length`` m, heading unknown (NaN)."""
    x = np.linspace(0.0, length, count)
    return np.c_[x, 0.0 * x, np.full(count, np.nan)]


def children(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (through /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {child for child, parent in parents.items() if parent in frontier}
        found |= frontier
    return {p for p in found if process_alive(p)}


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of ``pid``'s own threads (not its children)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def child_named(controller: int, name: str) -> int:
    """The controller's child process called ``name`` (its /proc/PID/comm)."""
    for pid in children(controller):
        with contextlib.suppress(OSError):
            if Path(f"/proc/{pid}/comm").read_text().strip() == name:
                return pid
    raise AssertionError(f"the controller {controller} has no {name} process: "
                         f"{children(controller)}")


def worker_of(controller: int) -> int:
    """The path worker (not the FollowPath server, nor multiprocessing's resource tracker)."""
    return child_named(controller, WORKER_NAME)


class Drive:
    """Controller and simulator (realtime, DRIVE_RATE) driving a straight path; the probe listens.

    Commands and odometry are kept with the probe's DDS receive timestamps (ns): the probe's
    own Python is not in the gaps.
    """

    def __init__(self, probe, processes, env) -> None:
        self.probe, self.processes = probe, processes
        self.controller = processes.start("controller", [
            installed_executable("controller"), *ros_args(PARAMS, {})], env)
        processes.start("simulator", [installed_executable("simulator"), *ros_args(
            PARAMS, {"mode": "realtime", "rate": DRIVE_RATE})], env)
        self.commands: dict[int, tuple[int, float]] = {}  # stamp -> (received ns, speed)
        self.odometry: dict[int, int] = {}  # stamp -> received ns
        node = probe.node
        node.create_subscription(
            TwistStamped, COMMAND_VELOCITY.name,
            lambda m, info: self.commands.setdefault(stamp_nanoseconds(m.header.stamp), (
                info["received_timestamp"], m.twist.linear.x)),
            qos_profile(COMMAND_VELOCITY.qos))
        node.create_subscription(
            Odometry, ODOMETRY.name,
            lambda m, info: self.odometry.setdefault(stamp_nanoseconds(m.header.stamp),
                                                     info["received_timestamp"]),
            qos_profile(ODOMETRY.qos))
        self.paths = node.create_publisher(PathMessage, REFERENCE_PATH.name,
                                           qos_profile(REFERENCE_PATH.qos))
        self.paths.publish(MESSAGES.path(0, "map", line_poses(601)))

    def log(self) -> str:
        return self.processes.log("controller")

    def wait_log(self, text: str, timeout: float, what: str, count: int = 1) -> None:
        def seen() -> bool:
            if self.controller.poll() is not None:
                pytest.fail(f"the controller exited:\n{self.log()}")
            return self.log().count(text) >= count
        self.probe.wait_for(seen, timeout, what)

    def wait_driving(self) -> None:
        def driving() -> bool:
            if self.controller.poll() is not None:
                pytest.fail(f"the controller exited:\n{self.log()}")
            return any(v > 0.5 for _, v in list(self.commands.values()))
        self.probe.wait_for(driving, 60.0, "the controller to drive")

    def worker(self) -> int:
        return self.probe.wait_for(self.find_worker, 30.0, "the path worker process")

    def find_worker(self) -> int | None:
        return self.find_child(WORKER_NAME)

    def driving_cpu_rate(self) -> float:
        """CPU s per s the controller spends on driving alone (over DRIVING_WINDOW)."""
        start = cpu_seconds(self.controller.pid), time.monotonic()
        time.sleep(DRIVING_WINDOW)
        return (cpu_seconds(self.controller.pid) - start[0]) / (time.monotonic() - start[1])

    def assert_answered(self, start_ns: int, end_ns: int) -> None:
        """Every odometry received in [start_ns, end_ns] (wall) answered, no gap near a stop.

        A bound on this loaded machine (2 cores, other suites) that holds without any path
        work too; the one-period target is benchmarks/path_build.py's.
        """
        window = [s for s, r in self.odometry.items() if start_ns <= r <= end_ns]
        assert len(window) >= 0.5 * DRIVE_RATE * (end_ns - start_ns) * 1e-9, "odometry stopped"
        assert all(s in self.commands for s in window), "odometry went unanswered"
        received = np.array(sorted(self.commands[s][0] for s in window), dtype=float)
        gaps = np.diff(received) * 1e-9
        assert gaps.max() < DEFAULT_ODOM_TIMEOUT, gaps.max()
        assert np.median(gaps) < 1.5 / DRIVE_RATE, np.median(gaps)

    def find_child(self, name: str) -> int | None:
        try:
            return child_named(self.controller.pid, name)
        except (AssertionError, OSError):
            return None


