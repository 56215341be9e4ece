# SPDX-License-Identifier: Apache-2.0
"""The FollowPath server's own process, with real controller and simulator processes over DDS.

- a 100,000-pose goal is decoded in the server process, not in the controller: over the
  goal's decoding the controller spends what driving costs, every odometry is answered and no
  gap between two commands comes near odom_timeout (served by the controller itself, rclpy
  held its executor 4.5 s to decode such a goal and 0.77 s more to serialize its path);
- a killed server process gives one log line and a new one, whose goals get feedback; one
  that ends before its server is up is not started again.

Its goals' feedback, results, cancels and preemption are test_nodes_drive_stack.py's; that it
dies with the controller is test_nodes_path_worker.py's.
"""

from __future__ import annotations

import os
import signal
import time

import pytest
from nav2_msgs.action import FollowPath
from rclpy.action import ActionClient
from ros_rig import MESSAGES, Drive, cpu_seconds, line_poses

from mpc_tracker.nodes import follow_path
from mpc_tracker.nodes.follow_path import SERVER_NAME, FollowPathServer


@pytest.fixture
def drive(ros_probe, ros_processes, ros_local_env) -> Drive:
    return Drive(ros_probe, ros_processes, ros_local_env)


def server_of(rig: Drive, other_than: int | None = None) -> int:
    def found() -> int | None:
        pid = rig.find_child(SERVER_NAME)
        return pid if pid != other_than else None
    return rig.probe.wait_for(found, 30.0, "the FollowPath server process")


def client_of(rig: Drive) -> ActionClient:
    client = ActionClient(rig.probe.node, FollowPath, "follow_path")
    rig.probe.wait_for(lambda: client.wait_for_server(timeout_sec=0.1), 30.0,
                         "the follow_path action server")
    return client


def send(rig: Drive, client: ActionClient, poses: int, feedback: list | None = None,
         attempts: int = 1) -> None:
    """Send a goal; again (a new goal) while no answer came within 30 s, up to ``attempts``.

    A client that still sees a killed server's endpoints (DDS forgets them only when their
    lease ends) may send its request before it has matched the new server's.
    """
    goal = FollowPath.Goal(path=MESSAGES.path(1, "map", line_poses(poses)),
                           controller_id="FollowPath")
    for _ in range(attempts):
        # From the probe's spinning thread: rclpy's ActionClient records a sent request
        # without a lock, racing the executor that takes its answer.
        future = rig.probe.in_spin_thread(lambda: client.send_goal_async(
            goal, feedback_callback=None if feedback is None else feedback.append))
        deadline = time.monotonic() + (120.0 if attempts == 1 else 30.0)
        while not future.done() and time.monotonic() < deadline:
            time.sleep(0.05)
        if future.done():
            assert future.result().accepted
            return
    raise AssertionError(f"no answer to {attempts} goals:\n{rig.log()}")


def test_a_100000_pose_goal_is_decoded_outside_the_controller(drive):  # noqa: F811
    client = client_of(drive)
    drive.wait_driving()
    server = server_of(drive)
    driving_rate = drive.driving_cpu_rate()
    cpu = cpu_seconds(drive.controller.pid), cpu_seconds(server)
    published = time.time_ns()
    send(drive, client, 100_000)
    drive.wait_log("new path: 100000 poses", 120.0, "the controller to take the goal's path")
    built = time.time_ns()
    extra_cpu = (cpu_seconds(drive.controller.pid) - cpu[0]
                 - driving_rate * (built - published) * 1e-9)
    server_cpu = cpu_seconds(server) - cpu[1]
    time.sleep(0.5)  # the last replies
    # CPU times do not depend on the machine's load: decoding the goal and serializing its
    # path is the server's (about 5 s of CPU here); the controller receives the bytes.
    assert server_cpu > 1.0, (server_cpu, extra_cpu)
    assert extra_cpu < 0.5 * server_cpu, (server_cpu, extra_cpu)
    drive.assert_answered(published, built)
    drive.wait_driving()


def test_a_killed_server_process_gives_one_line_and_a_new_server(drive):  # noqa: F811
    drive.wait_driving()
    first = server_of(drive)
    drive.wait_log("FollowPath server on", 30.0, "the server up")  # else it is not restarted
    os.kill(first, signal.SIGKILL)
    drive.wait_log("FollowPath server process ended", 10.0, "the line about the dead server")
    server_of(drive, other_than=first)
    drive.wait_log("FollowPath server on", 30.0, "the new server", count=2)
    feedback: list = []
    send(drive, client_of(drive), 501, feedback, attempts=3)
    drive.wait_log("new path: 501 poses", 60.0, "the new server's goal path")
    drive.probe.wait_for(lambda: len(feedback) > 3, 10.0, "feedback through the new server")
    log = drive.log()
    assert log.count("FollowPath server process ended") == 1, log
    assert "Traceback" not in log, log
    drive.wait_driving()


def _end_at_once(*_args) -> None:
    """A serving process's stand-in that ends at once (in the spawned child)."""
    os._exit(3)


def test_a_server_process_that_ends_before_it_is_up_is_not_started_again(ros_probe,  # noqa: F811
                                                                         monkeypatch):
    monkeypatch.setattr(follow_path, "serve", _end_at_once)
    starts = []
    start = FollowPathServer._start
    monkeypatch.setattr(FollowPathServer, "_start",
                        lambda self: (starts.append(1), start(self))[1])
    server = FollowPathServer(ros_probe.node, "follow_path", lambda _data: None,
                              lambda _reason: None)
    ros_probe.wait_for(lambda: server._closing, 30.0, "the server to be given up")
    time.sleep(1.5)  # a restart would come at once
    assert starts == [1]
    assert server._process.exitcode == 3 and not server.active
    server.close()  # still a clean close
