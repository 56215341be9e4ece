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

import os
import signal
import time

import pytest
from rclpy.serialization import serialize_message
from ros_processes import process_alive
from ros_rig import MESSAGES, Drive, children, cpu_seconds, line_poses

from mpc_tracker.nodes.follow_path import SERVER_NAME


def big_path() -> bytes:
    """100,000 poses along the short path's line, serialized (0.7 s: before any window)."""
    return serialize_message(MESSAGES.path(1, "map", line_poses(100_000)))


@pytest.fixture
def drive(ros_probe, ros_processes, ros_local_env) -> Drive:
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
    drive.paths.publish(MESSAGES.path(2, "map", line_poses(501)))
    drive.wait_log("new path: 501 poses", 60.0, "a path built by the new worker")
    os.kill(second, signal.SIGKILL)  # idle now
    drive.wait_log("path worker process", 10.0, "the line about the second", count=2)
    drive.paths.publish(MESSAGES.path(3, "map", line_poses(401)))
    drive.wait_log("new path: 401 poses", 60.0, "a path built by the third worker")
    log = drive.log()
    assert log.count("path worker process") == 2, log
    assert f"path worker process {first} died" in log and "Traceback" not in log, log
    assert "100000 poses" not in log  # the path being built when its worker died: dropped
    drive.wait_driving()
