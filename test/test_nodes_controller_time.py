# SPDX-License-Identifier: Apache-2.0
"""Clocks that lie, through a real controller process: future stamps, silence, a dead /clock.

- one odometry stamped 1e5 s in the future is refused with a stop, and the next good one is
  answered at once (it used to freeze the controller for 15 s integrating the gap);
- after the last odometry the stop comes within odom_timeout + 20 % (it came 0.5-1.5 s
  late);
- under use_sim_time with /clock dead the watchdog still stops the robot (it did not).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from ros_processes import installed_executable
from rosgraph_msgs.msg import Clock

from mpc_tracker.messages import MessageBuilder, rclpy_types, stamp_nanoseconds
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import CLOCK, COMMAND_VELOCITY, DIAGNOSTICS, ODOMETRY, REFERENCE_PATH

MESSAGES = MessageBuilder(rclpy_types)
ODOM_TIMEOUT = 0.5  # s, the default
PERIOD = 0.05  # s between odometry messages


class TimeRig:
    """A controller on a straight path, fed odometry (and optionally /clock) by the probe."""

    def __init__(self, probe, processes, env, sim_time: bool) -> None:
        from ament_index_python.packages import get_package_share_path

        share = get_package_share_path("mpc_tracker")
        self.probe, self.processes, self.sim_time = probe, processes, sim_time
        self.process = processes.start("controller", [
            installed_executable("controller"), "--ros-args",
            "--params-file", str(share / "config" / "params.yaml"),
            "-p", f"use_sim_time:={'true' if sim_time else 'false'}",
        ], env)
        node = probe.node
        self.path_publisher = node.create_publisher(Path, REFERENCE_PATH.name,
                                                    qos_profile(REFERENCE_PATH.qos))
        self.odom_publisher = node.create_publisher(Odometry, ODOMETRY.name,
                                                    qos_profile(ODOMETRY.qos))
        self.clock_publisher = node.create_publisher(Clock, CLOCK.name, qos_profile(CLOCK.qos))
        self.commands: list[tuple[float, TwistStamped]] = []
        node.create_subscription(TwistStamped, COMMAND_VELOCITY.name,
                                 lambda m: self.commands.append((time.monotonic(), m)),
                                 qos_profile(COMMAND_VELOCITY.qos))
        self.diagnostics: list[DiagnosticArray] = probe.collect(
            DiagnosticArray, DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos))
        self.sim_now_ns = 1_000_000_000_000  # the sim clock starts at 1000 s
        self.publishing = True
        self.clock_running = True
        self.offset_ns = 0  # added to the next odometry stamp only
        self.sent: list[tuple[float, int]] = []  # (monotonic time, stamp ns)
        self._lock = threading.Lock()
        x = np.linspace(0.0, 200.0, 401)
        self.path_publisher.publish(MESSAGES.path(0, "map", np.stack(
            (x, 0 * x, np.full(len(x), np.nan)), 1)))
        self.x = 0.0
        node.create_timer(PERIOD, self._tick)

    def _now_ns(self) -> int:
        if self.sim_time:
            return self.sim_now_ns
        return self.probe.node.get_clock().now().nanoseconds

    def _tick(self) -> None:
        with self._lock:
            if self.sim_time and self.clock_running:
                self.sim_now_ns += int(PERIOD * 1e9)
                self.clock_publisher.publish(MESSAGES.clock(self.sim_now_ns))
            if not self.publishing:
                return
            stamp = self._now_ns() + self.offset_ns
            self.offset_ns = 0
            moving = self.moving_speed()
            self.x += moving * PERIOD
            msg = MESSAGES.odometry(stamp, "map", "gps_link", (self.x, 0.0, 0.0),
                                    (moving, 0.0, 0.0))
            self.sent.append((time.monotonic(), stamp))
        self.odom_publisher.publish(msg)

    def moving_speed(self) -> float:
        return float(self.commands[-1][1].twist.linear.x) if self.commands else 0.0

    def replies_to(self, stamp: int) -> list[TwistStamped]:
        return [c for _, c in list(self.commands) if stamp_nanoseconds(c.header.stamp) == stamp]

    def wait_moving(self, what: str) -> None:
        def moving():
            self.assert_alive()
            return self.commands and self.commands[-1][1].twist.linear.x > 0.1
        self.probe.wait_for(moving, 30.0, what)

    def wait_first_stop_after(self, sent: float, what: str) -> float:
        """Monotonic time (s) of the first stop command received after ``sent``."""
        def stops():
            return [t for t, c in list(self.commands) if t > sent and c.twist.linear.x == 0.0]
        return self.probe.wait_for(stops, 5.0, what)[0]

    def assert_alive(self) -> None:
        if self.process.poll() is not None:
            pytest.fail(f"the controller exited:\n{self.processes.log('controller')}")


@pytest.fixture
def rig(ros_probe, ros_processes, ros_local_env):
    return TimeRig(ros_probe, ros_processes, ros_local_env, sim_time=False)


@pytest.fixture
def sim_rig(ros_probe, ros_processes, ros_local_env):
    return TimeRig(ros_probe, ros_processes, ros_local_env, sim_time=True)


def test_odometry_stamped_far_in_the_future_is_refused_and_the_next_is_answered(rig):
    rig.wait_moving("driving before the bad stamp")
    with rig._lock:
        rig.offset_ns = int(1e5 * 1e9)
        index = len(rig.sent)
    rig.probe.wait_for(lambda: len(rig.sent) > index + 1, 5.0, "the bad odometry to go out")
    bad_sent, bad_stamp = rig.sent[index]
    stop = rig.probe.wait_for(lambda: rig.replies_to(bad_stamp), 5.0, "a reply to it")[0]
    assert stop.twist.linear.x == 0.0
    good_sent, good_stamp = rig.sent[index + 1]
    rig.probe.wait_for(lambda: rig.replies_to(good_stamp), 2.0,
                       "the next odometry answered promptly (no freeze)")
    log = rig.processes.log("controller")
    assert "ahead of the clock" in log
    rig.wait_moving("driving again")


def test_silence_gets_a_stop_within_the_timeout_plus_20_percent(rig):
    rig.wait_moving("driving before the silence")
    with rig._lock:
        rig.publishing = False
        last_sent = rig.sent[-1][0]
    first_stop = rig.wait_first_stop_after(last_sent, "a stop after the silence")
    assert first_stop - last_sent <= 1.2 * ODOM_TIMEOUT, first_stop - last_sent
    assert first_stop - last_sent >= 0.9 * ODOM_TIMEOUT, first_stop - last_sent


def test_the_watchdog_fires_under_sim_time_with_the_clock_dead(sim_rig):
    rig = sim_rig
    rig.wait_moving("driving on the sim clock")
    with rig._lock:
        rig.publishing = False
        rig.clock_running = False
        last_sent = rig.sent[-1][0]
    first_stop = rig.wait_first_stop_after(last_sent, "a stop with /clock dead")
    assert first_stop - last_sent <= 1.2 * ODOM_TIMEOUT, first_stop - last_sent

