# SPDX-License-Identifier: Apache-2.0
"""A runtime parameter change that rebuilds a long path, with real processes over DDS.

``path_resolution`` 0.01 on a 1 km path is a 100,000-sample rebuild (seconds of CPU). It is
built in the controller's path worker process while the loop drives on with the previous
path, and swapped in between two steps: every odometry meanwhile is answered, no gap between
commands comes near odom_timeout, the CPU is the worker's (on the control thread the
controller paid all of it and sent nothing for seconds), the new resolution is in effect
afterwards, and replay-check reproduces the run from its bag to 1e-9.
"""

from __future__ import annotations

import re
import signal
import time

import numpy as np
import pytest
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMessage
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from ros_processes import installed_executable
from ros_rig import (
    DEFAULT_ODOM_TIMEOUT,
    DRIVE_RATE,
    DRIVING_WINDOW,
    MESSAGES,
    PARAMS,
    cpu_seconds,
    line_poses,
    ros_args,
    worker_of,
)

from mpc_tracker.analysis.evaluation import load_run
from mpc_tracker.analysis.replay_check import replay_check
from mpc_tracker.commands.common import load_values
from mpc_tracker.messages import stamp_nanoseconds
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import COMMAND_VELOCITY, ODOMETRY, REFERENCE_PATH

LENGTH = 1000.0  # m
RESOLUTION = 0.01  # m: 100,000 samples over LENGTH (path_max_samples is 1,000,000)


def drive_on(probe, commands, alive, steps: int = 120) -> None:
    """Wait for ``steps`` more commands (6 s at 20 Hz): the replies in flight land, and the
    bag holds more than the 100 steps replay-check is asked to compare, however long the
    builds before took."""
    target = len(commands) + steps

    def enough() -> bool:
        alive()
        return len(commands) >= target
    probe.wait_for(enough, 60.0, f"{steps} more commands")


@pytest.fixture
def run(ros_probe, ros_processes, ros_local_env, tmp_path):
    """Recorder, controller and simulator (realtime); the probe sends a 1 km path."""
    bag = tmp_path / "bag"
    ros_processes.start("recorder", [installed_executable("recorder"), "--ros-args",
                                     "-p", f"bag_path:={bag}", "-p", "compression:=none"],
                        ros_local_env)
    ros_probe.wait_for(lambda: "topics into" in ros_processes.log("recorder"), 30.0,
                       "the recorder to listen")
    controller = ros_processes.start("controller", [
        installed_executable("controller"), *ros_args(PARAMS, {})], ros_local_env)
    ros_processes.start("simulator", [installed_executable("simulator"), *ros_args(
        PARAMS, {"mode": "realtime", "rate": DRIVE_RATE})], ros_local_env)
    commands: dict[int, tuple[int, float]] = {}  # stamp -> (received ns, speed)
    odometry: dict[int, int] = {}  # stamp -> received ns
    node = ros_probe.node
    node.create_subscription(
        TwistStamped, COMMAND_VELOCITY.name,
        lambda m, info: commands.setdefault(stamp_nanoseconds(m.header.stamp), (
            info["received_timestamp"], m.twist.linear.x)), qos_profile(COMMAND_VELOCITY.qos))
    node.create_subscription(
        Odometry, ODOMETRY.name,
        lambda m, info: odometry.setdefault(stamp_nanoseconds(m.header.stamp),
                                            info["received_timestamp"]),
        qos_profile(ODOMETRY.qos))
    paths = node.create_publisher(PathMessage, REFERENCE_PATH.name,
                                  qos_profile(REFERENCE_PATH.qos))

    def alive() -> None:
        if controller.poll() is not None:
            pytest.fail(f"the controller exited:\n{ros_processes.log('controller')}")

    def heard() -> bool:  # re-sent until the controller has it (unchanged: not rebuilt)
        alive()
        paths.publish(MESSAGES.path(0, "map", line_poses(2001, LENGTH)))
        time.sleep(0.5)
        return "new path: 2001 poses" in ros_processes.log("controller")
    ros_probe.wait_for(heard, 60.0, "the path at the controller")
    for _ in range(4):  # the recorder, up before the probe, has discovered it too by now
        paths.publish(MESSAGES.path(0, "map", line_poses(2001, LENGTH)))
        time.sleep(0.5)

    def driving() -> bool:
        alive()
        return any(v > 1.0 for _, v in list(commands.values()))
    ros_probe.wait_for(driving, 60.0, "the controller to drive")
    return controller, commands, odometry, bag, alive


def test_a_path_resolution_change_on_a_long_path_never_holds_the_commands(
        run, ros_probe, ros_processes):
    controller, commands, odometry, bag, alive = run
    log = lambda: ros_processes.log("controller")  # noqa: E731
    worker = worker_of(controller.pid)
    start = cpu_seconds(controller.pid), time.monotonic()
    window_start = time.time_ns()
    time.sleep(DRIVING_WINDOW)
    floor = np.diff(sorted(r for r, _ in list(commands.values()) if r >= window_start)) * 1e-9
    driving_rate = (cpu_seconds(controller.pid) - start[0]) / (time.monotonic() - start[1])
    cpu = cpu_seconds(controller.pid), cpu_seconds(worker)
    published = time.time_ns()
    request = SetParameters.Request(parameters=[
        Parameter("path_resolution", value=RESOLUTION).to_parameter_msg()])
    [result] = ros_probe.call(SetParameters, "/controller/set_parameters", request).results
    assert result.successful, result.reason

    def applied() -> bool:
        alive()
        return "parameters applied: path_resolution=0.01" in log()
    ros_probe.wait_for(applied, 120.0, "the rebuilt path swapped in")
    built = time.time_ns()
    extra_cpu = (cpu_seconds(controller.pid) - cpu[0]
                 - driving_rate * (built - published) * 1e-9)
    worker_cpu = cpu_seconds(worker) - cpu[1]
    drive_on(ros_probe, commands, alive)  # the last replies, and driving on the rebuilt path
    window = [s for s, r in odometry.items() if published <= r <= built]
    answered = [s for s in window if s in commands]
    # Every command from the last before the change to the first after the swap: a callback
    # held through the rebuild shows as a gap there.
    every = sorted(r for r, _ in list(commands.values()))
    received = np.array([r for r in every if r < published][-1:]
                        + [r for r in every if published <= r <= built]
                        + [r for r in every if r > built][:1], dtype=float)
    gaps = np.diff(received) * 1e-9
    print(f"rebuild {1e-9 * (built - published):.2f} s, worker CPU {worker_cpu:.2f} s, "
          f"controller extra CPU {extra_cpu:.2f} s, {len(window) - len(answered)} of "
          f"{len(window)} odometry unanswered, command gaps max {gaps.max(initial=0):.3f} s "
          f"p99 {np.percentile(gaps, 99) if gaps.size else 0:.3f} s; without a rebuild max "
          f"{floor.max(initial=0):.3f} s")
    # The rebuild's CPU is the worker's; the controller only drives meanwhile.
    assert worker_cpu > 0.15, (worker_cpu, extra_cpu)
    assert extra_cpu < 0.5 * worker_cpu, (worker_cpu, extra_cpu)
    assert len(window) >= 0.5 * DRIVE_RATE * (built - published) * 1e-9, "odometry stopped"
    assert len(answered) == len(window), "odometry went unanswered"
    assert gaps.max() < DEFAULT_ODOM_TIMEOUT, gaps.max()
    assert np.median(gaps) < 1.5 / DRIVE_RATE, np.median(gaps)
    # The new resolution is in effect: the path tracked now has LENGTH / RESOLUTION samples.
    match = re.search(r"path_resolution=0.01; path built with them: (\d+) samples", log())
    assert match, log()
    assert abs(int(match.group(1)) - LENGTH / RESOLUTION) <= 10, match.group(0)
    assert any(v > 1.0 for s, (_, v) in commands.items() if s in odometry
               and odometry[s] > built), "driving on the rebuilt path"
    assert "Traceback" not in log(), log()
    # replay-check reproduces the run, the change included, from the bag.
    ros_processes.interrupt("recorder", signal.SIGINT)
    ros_processes.processes["recorder"].wait(timeout=30.0)
    recorded = load_run(bag)
    assert any(r.event == "parameters" for r in recorded.step_records)
    result = replay_check(recorded, load_values(PARAMS, "controller"), 1e-9)
    assert result.compared > 100, result.compared
    assert result.passed, (result.speed.describe("m/s"), result.steering.describe("rad"))


def test_a_new_path_during_the_rebuild_is_built_with_the_new_values(
        run, ros_probe, ros_processes):
    """The newest wins: the new path, built with the new resolution, swapped in with it."""
    controller, commands, odometry, bag, alive = run
    log = lambda: ros_processes.log("controller")  # noqa: E731
    request = SetParameters.Request(parameters=[
        Parameter("path_resolution", value=RESOLUTION).to_parameter_msg()])
    [result] = ros_probe.call(SetParameters, "/controller/set_parameters", request).results
    assert result.successful, result.reason
    node = ros_probe.node
    paths = node.create_publisher(PathMessage, REFERENCE_PATH.name,
                                  qos_profile(REFERENCE_PATH.qos))
    ros_probe.wait_for(lambda: paths.get_subscription_count() >= 2, 30.0, "the subscribers")
    published = time.time_ns()
    paths.publish(MESSAGES.path(7, "map", line_poses(2002, LENGTH)))

    def taken() -> bool:
        alive()
        return "new path: 2002 poses" in log()
    ros_probe.wait_for(taken, 120.0, "the new path swapped in")
    drive_on(ros_probe, commands, alive)
    text = log()
    assert text.count("parameters applied: path_resolution=0.01") == 1, text
    match = re.search(r"path_resolution=0.01; path built with them: (\d+) samples", text)
    assert match and abs(int(match.group(1)) - LENGTH / RESOLUTION) <= 10, text
    # Applied with the new path (logged right before it), or with the rebuilt one before it.
    window = [s for s, r in odometry.items() if r >= published]
    assert all(s in commands for s in window[:-3]), "odometry went unanswered"
    assert "Traceback" not in text, text
    ros_processes.interrupt("recorder", signal.SIGINT)
    ros_processes.processes["recorder"].wait(timeout=30.0)
    recorded = load_run(bag)
    result = replay_check(recorded, load_values(PARAMS, "controller"), 1e-9)
    assert result.compared > 100, result.compared
    assert result.passed, (result.speed.describe("m/s"), result.steering.describe("rad"))
