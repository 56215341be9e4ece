# SPDX-License-Identifier: Apache-2.0
"""The installed controller, as its own process over real DDS, fed by this test's node.

Each bad input is published into a running controller: it stops (or refuses), says so in
/diagnostics, stays up, and drives again once good input returns. Parameters change through
the SetParameters service. SIGINT/SIGTERM end it with a final stop command.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from pathlib import Path as FilePath

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from ros_processes import installed_executable

from mpc_tracker.control.model import VehicleGeometry
from mpc_tracker.messages import MessageBuilder, path_arrays, rclpy_types, stamp_seconds
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.params import SCHEMA
from mpc_tracker.topics import (
    COMMAND_VELOCITY,
    DIAGNOSTICS,
    ODOMETRY,
    PREDICTED_PATH,
    REFERENCE_HORIZON,
    REFERENCE_PATH,
)

TIMEOUT = 20.0  # s to wait for any one reaction (generous: 2 cores, other suites running)
GEOMETRY = VehicleGeometry()
MESSAGES = MessageBuilder(rclpy_types)


def straight_path(frame: str = "map", count: int = 101) -> Path:
    """A geometric path along x from the origin, 50 m long."""
    x = np.linspace(0.0, 50.0, count)
    return MESSAGES.path(0, frame, np.stack((x, 0 * x, np.full(count, np.nan)), 1))


class ControllerRig:
    """A controller process plus publishers of odometry and path in the test's node."""

    def __init__(self, probe, processes, env, share) -> None:
        self.probe = probe
        self.processes = processes
        self.process = processes.start(
            "controller",
            [installed_executable("controller"), "--ros-args",
             "--params-file", share / "config" / "params.yaml"],
            env,
        )
        node = probe.node
        self.path_publisher = node.create_publisher(Path, REFERENCE_PATH.name,
                                                    qos_profile(REFERENCE_PATH.qos))
        self.odom_publisher = node.create_publisher(Odometry, ODOMETRY.name,
                                                    qos_profile(ODOMETRY.qos))
        self.commands: list[TwistStamped] = probe.collect(
            TwistStamped, COMMAND_VELOCITY.name, qos_profile(COMMAND_VELOCITY.qos))
        self.diagnostics: list[DiagnosticArray] = probe.collect(
            DiagnosticArray, DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos))
        self.pose = np.array([0.0, 0.0, 0.0])
        self.frame = "map"
        self.age = 0.0  # s subtracted from the odometry stamp
        self.frozen_stamp: int | None = None  # a sensor repeating one fix
        self.garbled = False  # publish cut-off bytes instead of the message
        self.sent: list[tuple[int, int]] = []  # stamps of published odometry
        self._lock = threading.Lock()
        self.timer = node.create_timer(0.05, self._publish_odometry)

    def _publish_odometry(self) -> None:
        now = self.probe.node.get_clock().now()
        with self._lock:
            stamp = (now.nanoseconds - int(self.age * 1e9))
            if self.frozen_stamp is not None:
                stamp = self.frozen_stamp
            msg = MESSAGES.antenna_odometry(stamp, self.frame, "gps_link", self.pose,
                                            np.zeros(2), GEOMETRY)
            self.sent.append((msg.header.stamp.sec, msg.header.stamp.nanosec))
            if self.garbled:
                msg = serialize_message(msg)[:100]  # rclpy publishes bytes as they are
        self.odom_publisher.publish(msg)

    def set_odometry(self, pose=None, frame=None, age=None, frozen=False) -> int:
        """Change what is published from now on; returns the index of the next odometry."""
        with self._lock:
            self.frozen_stamp = (self.probe.node.get_clock().now().nanoseconds
                                 if frozen else None)
            if pose is not None:
                self.pose = np.asarray(pose, dtype=float)
            if frame is not None:
                self.frame = frame
            if age is not None:
                self.age = age
            return len(self.sent)

    def commands_after(self, index: int) -> list[TwistStamped]:
        """Replies to odometry published from ``index`` on."""
        stamps = set(self.sent[index:])
        return [c for c in list(self.commands)
                if (c.header.stamp.sec, c.header.stamp.nanosec) in stamps]

    def wait_command(self, index: int, moving: bool, what: str) -> TwistStamped:
        """The first reply since ``index`` that moves (v > 0) or stops (v == 0)."""
        def found():
            self.assert_alive()
            for c in self.commands_after(index):
                if (c.twist.linear.x > 0.0) == moving:
                    return c
            return None
        return self.probe.wait_for(found, TIMEOUT, what)

    def wait_status(self, level: int, text: str, what: str) -> DiagnosticStatus:
        """A diagnostics status of ``level`` whose message contains ``text``."""
        def found():
            self.assert_alive()
            for array in list(self.diagnostics):
                for status in array.status:
                    if status.level == level and text in status.message:
                        return status
            return None
        return self.probe.wait_for(found, TIMEOUT, what)

    def clear(self) -> None:
        self.diagnostics.clear()

    def drive(self, what: str) -> None:
        """Good odometry: the controller drives and reports OK."""
        self.clear()
        index = self.set_odometry(pose=[0.0, 0.0, 0.0], frame="map", age=0.0)
        self.wait_command(index, moving=True, what=f"a moving command ({what})")
        self.wait_status(DiagnosticStatus.OK, "", f"an OK diagnostic ({what})")

    def assert_alive(self) -> None:
        if self.process.poll() is not None:
            pytest.fail(f"the controller exited:\n{self.processes.log('controller')}")


@pytest.fixture
def rig(ros_probe, ros_processes, ros_local_env):
    from ament_index_python.packages import get_package_share_path

    rig = ControllerRig(ros_probe, ros_processes, ros_local_env,
                        get_package_share_path("mpc_tracker"))
    rig.path_publisher.publish(straight_path())
    rig.drive("start")
    yield rig
    rig.timer.cancel()


def test_a_good_path_and_odometry_give_one_moving_command_per_odometry(rig):
    index = rig.set_odometry()
    rig.probe.wait_for(lambda: len(rig.sent) >= index + 20, TIMEOUT, "20 odometry messages")
    rig.probe.wait_for(lambda: len(rig.commands_after(index)) >= 15, TIMEOUT, "15 replies")
    replies = rig.commands_after(index)
    stamps = [(c.header.stamp.sec, c.header.stamp.nanosec) for c in replies]
    assert len(stamps) == len(set(stamps)), "more than one command for an odometry message"
    assert all(c.twist.linear.x > 0.0 for c in replies)
    # Straight path, robot on it: no steering (angular.z = v tan(alpha) / L = 0).
    assert all(abs(c.twist.angular.z) < 1e-6 for c in replies)


def test_the_plan_the_reference_and_the_diagnostics_are_published(rig):
    qos = qos_profile(PREDICTED_PATH.qos)
    predicted = rig.probe.collect(Path, f"/controller/{PREDICTED_PATH.name[2:]}", qos)
    horizon = rig.probe.collect(Path, f"/controller/{REFERENCE_HORIZON.name[2:]}", qos)
    rig.clear()
    rig.probe.wait_for(lambda: predicted and horizon, TIMEOUT, "plan and reference horizon")
    for msg in (predicted[-1], horizon[-1]):
        assert msg.header.frame_id == "map"
        assert len(msg.poses) == 21  # horizon_steps + 1
    poses, stamps = path_arrays(predicted[-1])
    np.testing.assert_allclose(np.diff(stamps), 0.1, atol=1e-6)  # step_time apart (wall stamps)
    # Starts at the (filtered) robot position and runs ahead along the path.
    assert np.hypot(*poses[0, :2]) < 0.1 and poses[-1, 0] > poses[0, 0] + 0.1
    status = rig.wait_status(DiagnosticStatus.OK, "tracking", "an OK diagnostic")
    values = {v.key: v.value for v in status.values}
    for key in ("solve_time_ms", "compute_time_ms", "solver_status", "iterations",
                "cross_track_error_m", "heading_error_rad", "steering_angle_rad", "speed_mps",
                "fallback_count", "progress_m", "status", "wheel_speed_bias_mps"):
        assert key in values, key
    assert values["solver_status"] == "solved" and values["fallback_count"] == "0"
    assert float(values["cross_track_error_m"]) == pytest.approx(0.0, abs=1e-6)


BAD_ODOMETRY = [
    ({"pose": [math.nan, 0.0, 0.0]}, "NaN or Inf"),
    ({"pose": [0.0, math.inf, 0.0]}, "NaN or Inf"),
    ({"age": 2.0}, "s old (odom_timeout 0.5 s)"),
]


def test_bad_odometry_stops_warns_and_recovers(rig):
    for bad, text in BAD_ODOMETRY:
        rig.clear()
        index = rig.set_odometry(**bad)
        rig.wait_command(index, moving=False, what=f"a stop command for {bad}")
        status = rig.wait_status(DiagnosticStatus.WARN, text, f"a WARN diagnostic '{text}'")
        assert {v.key: v.value for v in status.values}["speed_mps"] == "0"
        rig.drive(f"after the bad odometry {bad}")
    rig.assert_alive()


def test_unreadable_odometry_bytes_stop_with_an_error_and_the_controller_recovers(rig):
    rig.clear()
    count = len(rig.commands)
    with rig._lock:
        rig.garbled = True
    status = rig.wait_status(DiagnosticStatus.ERROR, "odometry could not be read",
                             "an ERROR diagnostic for unreadable odometry")
    assert "deserialize" in status.message  # rclpy's reason, in one line
    stops = [c for c in list(rig.commands)[count:] if c.twist.linear.x == 0.0]
    assert stops, "no stop command for unreadable odometry"
    assert "odometry could not be read" in rig.processes.log("controller")
    with rig._lock:
        rig.garbled = False
    rig.drive("after unreadable odometry")


def test_a_frozen_sensor_repeating_one_fix_gets_a_stop_not_the_old_command(rig):
    rig.drive("before the sensor freezes")
    index = rig.set_odometry(pose=[0.0, 0.0, 0.0], frozen=True)
    stop = rig.wait_command(index, moving=False, what="a stop once the repeated fix is stale")
    rig.wait_status(DiagnosticStatus.WARN, "old (odom_timeout",
                    "a WARN diagnostic about the old odometry")
    seen = len(rig.commands)
    time.sleep(1.5)  # the watchdog runs every second; the fix keeps coming at 20 Hz
    later = list(rig.commands)[seen:]
    assert later, "the controller stopped answering the repeated odometry"
    assert all(c.twist.linear.x == 0.0 for c in later), "an old moving command was re-sent"
    assert stop.header.stamp == later[-1].header.stamp
    rig.drive("after the sensor recovers")


BAD_PATHS = [
    ("other frame", lambda: straight_path(frame="odom"), DiagnosticStatus.ERROR,
     "path frame 'odom' differs from odometry frame 'map'"),
    ("empty", lambda: MESSAGES.path(0, "map", np.zeros((0, 3))), DiagnosticStatus.WARN,
     "reference path refused"),
    ("one pose", lambda: straight_path(count=1), DiagnosticStatus.WARN,
     "reference path refused"),
    ("all identical", lambda: MESSAGES.path(0, "map", np.tile([3.0, 4.0, math.nan], (20, 1))),
     DiagnosticStatus.WARN, "reference path refused"),
]


def test_bad_paths_stop_the_robot_and_a_good_path_resumes(rig):
    for name, path, level, text in BAD_PATHS:
        rig.clear()
        rig.path_publisher.publish(path())
        rig.wait_status(level, text, f"diagnostics '{text}' for the {name} path")
        index = rig.set_odometry()
        stop = rig.wait_command(index, moving=False, what=f"stop commands ({name} path)")
        assert stop.twist.angular.z == 0.0
        rig.path_publisher.publish(straight_path())
        rig.drive(f"after the {name} path")
    rig.assert_alive()


def set_parameters(rig, **values) -> list:
    request = SetParameters.Request(parameters=[
        Parameter(k, value=v).to_parameter_msg() for k, v in values.items()])
    return rig.probe.call(SetParameters, "/controller/set_parameters", request).results


def get_parameter(rig, name: str):
    response = rig.probe.call(GetParameters, "/controller/get_parameters",
                              GetParameters.Request(names=[name]))
    return response.values[0]


def test_every_schema_parameter_is_declared_with_its_description_and_range(rig):
    names = [spec.name for spec in SCHEMA if "controller" in spec.nodes]
    response = rig.probe.call(DescribeParameters, "/controller/describe_parameters",
                              DescribeParameters.Request(names=names))
    described = {d.name: d for d in response.descriptors}
    assert set(described) == set(names)
    for spec in SCHEMA:
        if "controller" not in spec.nodes:
            continue
        descriptor = described[spec.name]
        assert descriptor.description.startswith(spec.description)
        assert descriptor.read_only == spec.read_only
        if spec.kind is int:
            [limits] = descriptor.integer_range
            assert (limits.from_value, limits.to_value) == (spec.minimum, spec.maximum)
        elif spec.kind is float:
            [limits] = descriptor.floating_point_range
            assert (limits.from_value, limits.to_value) == (spec.minimum, spec.maximum)
        if spec.choices:
            assert all(choice in descriptor.additional_constraints for choice in spec.choices)


INVALID_CHANGES = [
    ("horizon_steps", 500, "out of range"),
    ("odom_timeout", -1.0, "out of range"),
    ("state_weights", [1.0, -2.0, 3.0], "below the minimum"),
    ("state_weights", [1.0, 2.0], "expected 3 numbers"),
    ("model", "magic", "not one of exact, study"),
    ("step_time", 1, "Wrong parameter type"),
    ("path_durability", "volatile", "read-only"),
    ("use_measured_twist", "sometimes", "not one of auto, true, false"),
    ("use_measured_twist", 1.5, "expected a string"),
]


def test_an_invalid_parameter_change_is_rejected_with_its_reason(rig):
    for name, value, reason in INVALID_CHANGES:
        before = get_parameter(rig, name)
        [result] = set_parameters(rig, **{name: value})
        assert not result.successful, (name, value)
        assert reason in result.reason, (name, value, result.reason)
        assert get_parameter(rig, name) == before
    rig.drive("after the rejected changes")


def test_use_measured_twist_takes_the_bools_ros_parses_true_and_false_into(rig):
    """``-p use_measured_twist:=true`` and ``ros2 param set ... true`` arrive as bools."""
    assert get_parameter(rig, "use_measured_twist").string_value == "auto"
    for value, meaning in ((False, "false"), (True, "true"), ("auto", "auto")):
        [result] = set_parameters(rig, use_measured_twist=value)
        assert result.successful, (value, result.reason)
        rig.probe.wait_for(lambda meaning=meaning: f"use_measured_twist={meaning}" in
                           rig.processes.log("controller"), TIMEOUT, f"{meaning} to apply")
    rig.drive("after the changes")


def test_a_valid_parameter_change_applies_at_the_next_cycle_without_dropping_commands(rig):
    index = rig.set_odometry()
    [result] = set_parameters(rig, horizon_steps=12)
    assert result.successful, result.reason
    assert get_parameter(rig, "horizon_steps").integer_value == 12
    rig.probe.wait_for(lambda: "parameters applied: horizon_steps=12" in
                       rig.processes.log("controller"), TIMEOUT, "the change to apply")
    rig.probe.wait_for(lambda: len(rig.sent) >= index + 30, TIMEOUT, "30 more odometry")
    sent = rig.sent[index:index + 20]
    replied = {(c.header.stamp.sec, c.header.stamp.nanosec) for c in rig.commands}
    # Best-effort odometry may lose a message; every one that arrived got its command.
    assert len([s for s in sent if s in replied]) >= 18
    assert all(c.twist.linear.x > 0.0 for c in rig.commands_after(index))


def test_a_solver_failure_falls_back_reports_an_error_and_recovers(rig):
    rig.clear()
    [limit, tolerance] = set_parameters(rig, solver_max_iterations=10, solver_tolerance=1e-9)
    assert limit.successful and tolerance.successful
    status = rig.wait_status(DiagnosticStatus.ERROR, "maximum iterations reached",
                             "an ERROR diagnostic for the failed solve")
    values = {v.key: v.value for v in status.values}
    assert values["status"] == "fallback_stop"
    assert int(values["fallback_count"]) >= 1
    index = rig.set_odometry()
    rig.wait_command(index, moving=False, what="the fallback's stop command")
    rig.assert_alive()
    set_parameters(rig, solver_max_iterations=4000, solver_tolerance=1e-5)
    rig.drive("after the solver settings are restored")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_shutdown_sends_a_final_stop_command(rig, sig):
    rig.timer.cancel()  # no more odometry: a command without an odometry stamp is the final one
    rig.processes.interrupt("controller", sig)
    assert rig.process.wait(timeout=TIMEOUT) == 0, rig.processes.log("controller")
    sent = set(rig.sent)

    def final():
        return [c for c in list(rig.commands)
                if (c.header.stamp.sec, c.header.stamp.nanosec) not in sent]

    [stop] = rig.probe.wait_for(final, TIMEOUT, "the final command")
    assert stop.twist.linear.x == 0.0
    assert stamp_seconds(stop.header.stamp) > 0.0
    assert "sent the final stop command" in rig.processes.log("controller")


def test_a_cpu_wakeup_latency_request_is_held_while_the_node_runs(
    ros_processes, ros_local_env
):
    """cpu_wakeup_latency_us >= 0: the device stays open until the node ends; or a warning."""
    process = ros_processes.start(
        "controller",
        [installed_executable("controller"), "--ros-args", "-p", "cpu_wakeup_latency_us:=0"],
        ros_local_env,
    )
    device = "/dev/cpu_dma_latency"
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        log = ros_processes.log("controller")
        if "CPU wake-up latency" in log:
            break
        assert process.poll() is None, log
        time.sleep(0.05)
    else:
        pytest.fail("no word about the latency request:\n" + ros_processes.log("controller"))
    if "holding a CPU wake-up latency request of 0 us" in log:
        open_files = [os.readlink(fd) for fd in FilePath(f"/proc/{process.pid}/fd").iterdir()]
        assert device in open_files
    else:  # no permission here: the node says why and runs on
        assert f"cannot request a CPU wake-up latency of 0 us: {device}" in log
        assert "running without it" in log
        assert not os.access(device, os.W_OK)
    ros_processes.interrupt("controller")
    assert process.wait(timeout=TIMEOUT) == 0, ros_processes.log("controller")


def test_a_changed_odom_timeout_is_the_watchdog_s_from_then_on(rig):
    """The watchdog's timer is replaced by one at the new period (the old one destroyed)."""
    [result] = set_parameters(rig, odom_timeout=1.5)
    assert result.successful, result.reason
    rig.probe.wait_for(lambda: "odom_timeout=1.5" in rig.processes.log("controller"), TIMEOUT,
                       "the change taken")
    rig.drive("after the change")
    rig.timer.cancel()  # the odometry stops
    moving = len(rig.commands)
    rig.probe.wait_for(lambda: "no odometry for more than 1.5 s: stopping"
                       in rig.processes.log("controller"), TIMEOUT, "the watchdog's stop")
    rig.probe.wait_for(lambda: len(rig.commands) > moving
                       and rig.commands[-1].twist.linear.x == 0.0, TIMEOUT, "the stop command")
    rig.assert_alive()
