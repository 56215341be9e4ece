# SPDX-License-Identifier: Apache-2.0
"""The controller's path worker process, with real controller and simulator processes over DDS.

- a 100,000-pose path published while the simulator drives is decoded and built in the worker
  process (its CPU time is the worker's, not the controller's), every odometry is answered
  and no gap between two commands comes near odom_timeout (on a worker thread the build held
  the interpreter 0.15-0.25 s at a time; the one-period target is benchmarks/path_build.py's,
  a wall time this shared machine cannot keep in a test);
- the worker and the FollowPath server die with the controller: SIGINT, SIGTERM (its final
  stop still goes out) and SIGKILL, also while the worker builds a big path, leave no process
  behind;
- a killed worker gives one log line and a new worker, and paths are still taken.
"""

from __future__ import annotations

import contextlib
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from ament_index_python.packages import get_package_share_path
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMessage
from rclpy.serialization import serialize_message
from ros_processes import (  # noqa: F401 - fixtures
    installed_executable,
    process_alive,
    ros_domain,
    ros_local_env,
    ros_probe,
    ros_processes,
)
from test_nodes_lockstep import ros_args

from mpc_tracker.messages import MessageBuilder, rclpy_types, stamp_nanoseconds
from mpc_tracker.nodes.follow_path import SERVER_NAME
from mpc_tracker.nodes.path_builder import WORKER_NAME
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import COMMAND_VELOCITY, ODOMETRY, REFERENCE_PATH

PARAMS = get_package_share_path("mpc_tracker") / "config" / "params.yaml"
MESSAGES = MessageBuilder(rclpy_types)
RATE = 20.0  # Hz: odometry from the simulator
ODOM_TIMEOUT = 0.5  # s, the default: a gap this long would stop the robot
LENGTH = 300.0  # m of straight path along x, from the simulator's start
DRIVING_WINDOW = 3.0  # s: the controller's CPU time per second of driving is measured over it


def line(count: int, length: float = LENGTH) -> np.ndarray:
    x = np.linspace(0.0, length, count)
    return np.c_[x, 0.0 * x, np.full(count, np.nan)]


def big_path() -> bytes:
    """100,000 poses along the short path's line, serialized (0.7 s: before any window)."""
    return serialize_message(MESSAGES.path(1, "map", line(100_000)))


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
    """Controller and simulator (realtime, RATE Hz) driving a straight path; the probe listens.

    Commands and odometry are kept with the probe's DDS receive timestamps (ns): the probe's
    own Python is not in the gaps.
    """

    def __init__(self, probe, processes, env) -> None:
        self.probe, self.processes = probe, processes
        self.controller = processes.start("controller", [
            installed_executable("controller"), *ros_args(PARAMS, {})], env)
        processes.start("simulator", [installed_executable("simulator"), *ros_args(
            PARAMS, {"mode": "realtime", "rate": RATE})], env)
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
        self.paths.publish(MESSAGES.path(0, "map", line(601)))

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
        assert len(window) >= 0.5 * RATE * (end_ns - start_ns) * 1e-9, "odometry stopped"
        assert all(s in self.commands for s in window), "odometry went unanswered"
        received = np.array(sorted(self.commands[s][0] for s in window), dtype=float)
        gaps = np.diff(received) * 1e-9
        assert gaps.max() < ODOM_TIMEOUT, gaps.max()
        assert np.median(gaps) < 1.5 / RATE, np.median(gaps)

    def find_child(self, name: str) -> int | None:
        try:
            return child_named(self.controller.pid, name)
        except (AssertionError, OSError):
            return None


@pytest.fixture
def drive(ros_probe, ros_processes, ros_local_env):  # noqa: F811 - fixtures
    return Drive(ros_probe, ros_processes, ros_local_env)


def test_a_100000_pose_path_is_built_in_the_worker_while_every_odometry_is_answered(drive):
    drive.wait_driving()
    data = big_path()
    worker = drive.find_worker()  # None on a controller building on a thread
    driving_rate = drive.driving_cpu_rate()
    cpu = cpu_seconds(drive.controller.pid), cpu_seconds(worker) if worker else 0.0
    published = time.time_ns()
    drive.paths.publish(data)
    drive.wait_log("new path: 100000 poses", 120.0, "the controller to take the big path")
    built = time.time_ns()
    extra_cpu = (cpu_seconds(drive.controller.pid) - cpu[0]
                 - driving_rate * (built - published) * 1e-9)
    worker_cpu = (cpu_seconds(worker) if worker else 0.0) - cpu[1]
    time.sleep(0.5)  # the last replies
    # CPU times, unlike wall times, do not depend on the machine's load. Decoding and
    # building 100,000 poses costs 1.4-1.7 s of CPU here: the worker's. The controller only
    # drives meanwhile (plus receiving the message): on a thread it paid all of it.
    assert worker_cpu > 1.0, (worker_cpu, extra_cpu)
    assert extra_cpu < 0.5 * worker_cpu, (worker_cpu, extra_cpu)
    drive.assert_answered(published, built)  # the build does not block the control path
    drive.wait_driving()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL],
                         ids=["SIGINT", "SIGTERM", "SIGKILL"])
def test_the_worker_dies_with_the_controller_also_mid_build(drive, sig):
    drive.wait_driving()
    worker = drive.worker()
    server = drive.probe.wait_for(lambda: drive.find_child(SERVER_NAME), 30.0,
                                  "the FollowPath server process")
    family = children(drive.controller.pid)
    assert {worker, server} <= family
    drive.paths.publish(big_path())
    time.sleep(1.0)  # the worker is decoding or building it
    os.kill(drive.controller.pid, sig)  # the controller alone, not its process group
    drive.controller.wait(timeout=10.0)
    deadline = time.monotonic() + 10.0
    while any(process_alive(p) for p in family) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [p for p in family if process_alive(p)], f"left behind: {family}"
    if sig != signal.SIGKILL:
        assert drive.controller.returncode == 0, drive.log()
        assert "sent the final stop command" in drive.log()
        assert "Traceback" not in drive.log(), drive.log()


def test_a_killed_worker_gives_one_line_and_a_new_worker(drive):
    drive.wait_driving()
    first = drive.worker()
    drive.paths.publish(big_path())
    time.sleep(1.0)  # building it
    os.kill(first, signal.SIGKILL)
    drive.wait_log("path worker process", 10.0, "the line about the dead worker")
    second = drive.worker()
    assert second != first
    drive.paths.publish(MESSAGES.path(2, "map", line(501)))
    drive.wait_log("new path: 501 poses", 60.0, "a path built by the new worker")
    os.kill(second, signal.SIGKILL)  # idle now
    drive.wait_log("path worker process", 10.0, "the line about the second", count=2)
    drive.paths.publish(MESSAGES.path(3, "map", line(401)))
    drive.wait_log("new path: 401 poses", 60.0, "a path built by the third worker")
    log = drive.log()
    assert log.count("path worker process") == 2, log
    assert f"path worker process {first} died" in log and "Traceback" not in log, log
    assert "100000 poses" not in log  # the path being built when its worker died: dropped
    drive.wait_driving()
