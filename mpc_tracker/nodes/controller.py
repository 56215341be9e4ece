# SPDX-License-Identifier: Apache-2.0
"""The controller node: odometry and a reference path in, one command per odometry out.

A page of glue around :class:`~mpc_tracker.control.tracker.MpcTracker`. Time is the odometry's stamp
(sim time under ``use_sim_time``), so the decisions are the offline loop's. What it refuses,
always with a stop command (speed 0, steering held), a throttled log line and diagnostics:

- odometry that cannot be read (ERROR), with NaN/Inf, or older than ``odom_timeout`` by the
  node's clock (WARN);
- a path in another frame than the odometry: there is no TF here (ERROR);
- a path the core rejects (empty, one pose, degenerate, ...) (WARN).

Before any path has arrived it does not command at all. The MPC's own failures give the
core's fallback command and a WARN/ERROR diagnostic. Parameter changes are validated when set
and take effect at the next odometry; SIGINT/SIGTERM send a final stop command.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMessage
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node

from mpc_tracker.analysis.latency_stats import LatencyHistogram
from mpc_tracker.control.mpc import MpcSettings, MpcStatus
from mpc_tracker.control.reference import PathError, path_reference
from mpc_tracker.control.tracker import MpcTracker, TrackingStep, step_values
from mpc_tracker.nodes.cdr import OdometryFix, command_bytes, parse_odometry, path_bytes
from mpc_tracker.nodes.conversions import (
    diagnostics_message,
    path_arrays,
    qos_profile,
)
from mpc_tracker.nodes.parameters import NodeParameters
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.topics import (
    COMMAND_VELOCITY,
    DIAGNOSTICS,
    ODOMETRY,
    PREDICTED_PATH,
    REFERENCE_HORIZON,
    REFERENCE_PATH,
)

LOG_REPEAT = 2.0  # s between repeats of the same warning
IDLE_PERIOD = 1.0  # s (wall): diagnostics at least this often; odometry watchdog

# Diagnostic level of each tracking status.
STATUS_LEVELS = {
    MpcStatus.SOLVED.value: "ok",
    MpcStatus.SOLVED_INACCURATE.value: "warn",
    MpcStatus.FALLBACK_SHIFTED.value: "warn",
    MpcStatus.FALLBACK_STOP.value: "error",
    MpcStatus.INVALID_INPUT.value: "error",
    "reference_warning": "warn",
    "goal_reached": "ok",
}


class Controller(Node):
    """LTV-MPC tracking of the GPS antenna point."""

    def __init__(self) -> None:
        super().__init__("controller")
        self.parameters = NodeParameters(self, "controller")
        values = self.parameters.values
        self.settings = MpcSettings.from_parameters(values)
        self.tracker = self._new_tracker()
        self.path: PathMessage | None = None
        self.path_problem = ""  # why the last path was refused
        self.started = False  # rate limits start from the first accepted odometry's motion
        self.command = np.zeros(2)  # last command sent [v, alpha]
        self.fallback_count = 0
        self._answered: tuple[tuple, bytes] | None = None  # last odometry key, reply (CDR)
        self._last_odometry_ns: int | None = None
        self._diagnostics: tuple[str, str, dict[str, Any]] = ("warn", "no odometry yet", {})
        self._diagnostics_sent_ns: int | None = None
        self._diagnostics_sent_wall = 0.0
        self._logged: dict[str, float] = {}
        self.latency = LatencyHistogram()  # every step's receive -> publish (ms)

        self.command_publisher = self.create_publisher(
            TwistStamped, COMMAND_VELOCITY.name, qos_profile(COMMAND_VELOCITY.qos)
        )
        self.predicted_publisher = self.create_publisher(
            PathMessage, PREDICTED_PATH.name, qos_profile(PREDICTED_PATH.qos)
        )
        self.horizon_publisher = self.create_publisher(
            PathMessage, REFERENCE_HORIZON.name, qos_profile(REFERENCE_HORIZON.qos)
        )
        self.diagnostics_publisher = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos)
        )
        latched = values["path_durability"] == "transient_local"
        self.create_subscription(
            PathMessage, REFERENCE_PATH.name, self._on_path,
            qos_profile(REFERENCE_PATH.qos, transient_local=latched),
        )
        # Raw: parse_odometry reads the bytes 8x faster than rclpy builds the message.
        self.create_subscription(Odometry, ODOMETRY.name, self._on_odometry,
                                 qos_profile(ODOMETRY.qos), raw=True)
        self.create_timer(IDLE_PERIOD, self._on_idle,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _new_tracker(self) -> MpcTracker:
        values = self.parameters.values
        return MpcTracker(self.settings, delay_compensation=values["delay_compensation"],
                          measurement_filter_time=values["measurement_filter_time"])

    # -- inputs --------------------------------------------------------------------------
    def _on_path(self, msg: PathMessage) -> None:
        self.path = msg
        self._use_path()

    def _use_path(self) -> None:
        """Build the reference from the last path with the current parameters."""
        msg = self.path
        poses, stamps = path_arrays(msg)
        try:
            reference = path_reference(poses, stamps, self.parameters.values)
        except PathError as error:
            self.path_problem = str(error)
            self.tracker.set_reference(None)
            self._log("path", "warn", f"reference path refused, not driving: {error}")
            return
        self.path_problem = ""
        self.tracker.set_reference(reference)
        kind = "timed trajectory" if stamps is not None else "path"
        self.get_logger().info(
            f"new {kind}: {len(poses)} poses in frame '{msg.header.frame_id}'"
        )

    def _take_parameter_changes(self) -> None:
        """Apply accepted changes: a tracker with the new settings, the path rebuilt with them.

        The new tracker starts from the last command sent, so the rate limits continue from
        what the vehicle does and no odometry goes unanswered.
        """
        changes = self.parameters.take_changes()
        if not changes:
            return
        previous = self.tracker.previous_command
        self.settings = MpcSettings.from_parameters(self.parameters.values)
        self.tracker = self._new_tracker()
        if previous is not None:
            self.tracker.start_from(previous)
        if self.path is not None:
            self._use_path()
        self.get_logger().info(
            "parameters applied: " + ", ".join(f"{k}={v}" for k, v in sorted(changes.items()))
        )

    def _on_odometry(self, data: bytes, info: dict[str, int]) -> None:
        """Answer one serialized Odometry; ``info`` is the middleware's message info.

        Its ``received_timestamp`` (system clock, ns) is when DDS handed the message to this
        process, before the executor got to it: the start of the reported latency.
        """
        called = time.perf_counter()
        try:
            msg = parse_odometry(data)
        except ValueError as error:
            self._stop(None, None, "unreadable", "error", f"odometry could not be read: {error}")
            return
        key = (*msg.stamp, msg.frame_id, *msg.position[:2])
        now_ns = self.get_clock().now().nanoseconds
        if self._answered is not None and self._answered[0] == key and (
            now_ns * 1e-9 - msg.stamp_s <= self.parameters.values["odom_timeout"]
        ):
            # The same odometry, re-sent (lockstep start): the same answer. A frozen sensor
            # repeating an old fix falls through to the age check and gets a stop.
            self.command_publisher.publish(self._answered[1])
            return
        self._last_odometry_ns = now_ns
        self._take_parameter_changes()
        if self.path is None:
            self._log("waiting", "warn", "waiting for reference_path: not commanding")
            self._report("warn", "waiting for reference_path: not commanding", {})
            return
        state = msg.state()
        refusal = self._refusal(msg, state, now_ns)
        if refusal is not None:
            self._stop(msg, key, *refusal)
            return
        if not self.started:
            self.tracker.start_from(msg.motion(self.settings.geometry))
            self.started = True
        step = self.tracker.step(msg.stamp_s, state)
        self._send(step.command, msg, key)
        published_ns, callback_s = time.time_ns(), time.perf_counter() - called
        # Everything below happens after the command is out.
        latencies = {"callback_to_publish_ms": 1e3 * callback_s}
        if info.get("received_timestamp", 0) > 0:  # an RMW may leave it unset (0)
            latencies["receive_to_publish_ms"] = 1e-6 * (
                published_ns - info["received_timestamp"])
            self.latency.add(latencies["receive_to_publish_ms"])
        self._publish_plan(step, msg)
        self._report_step(step, state, latencies)

    def _refusal(
        self, msg: OdometryFix, state: np.ndarray, now_ns: int
    ) -> tuple[str, str, str] | None:
        """(kind, level, reason) when this odometry must not be driven on (clock at ``now_ns``)."""
        if not np.all(np.isfinite(state)):
            return "nonfinite", "warn", f"odometry contains NaN or Inf: {state.tolist()}"
        age = (now_ns * 1e-9) - msg.stamp_s
        timeout = self.parameters.values["odom_timeout"]
        if age > timeout:
            return "stale", "warn", f"odometry is {age:.3g} s old (odom_timeout {timeout:g} s)"
        path_frame, odom_frame = self.path.header.frame_id, msg.frame_id
        if path_frame != odom_frame:
            return "frame", "error", (
                f"path frame '{path_frame}' differs from odometry frame '{odom_frame}' "
                "(no TF here): refusing the path"
            )
        if self.path_problem:
            return "path", "warn", f"reference path refused: {self.path_problem}"
        return None

    # -- outputs -------------------------------------------------------------------------
    def _send(
        self, command: np.ndarray, odometry: OdometryFix | None, key: tuple | None
    ) -> None:
        stamp = odometry.stamp if odometry else self.get_clock().now().to_msg()
        frame = odometry.child_frame_id if odometry else ""
        reply = command_bytes(command, self.settings.geometry.wheelbase, stamp, frame)
        self.command_publisher.publish(reply)  # a TwistStamped, serialized here
        self.command = np.asarray(command, dtype=float)
        if key is not None:
            self._answered = (key, reply)

    def _stop(
        self, msg: OdometryFix | None, key: tuple | None, kind: str, level: str, reason: str
    ) -> None:
        command = np.array([0.0, self.command[1]])
        if key is None:
            self._answered = None  # no odometry behind this stop: never re-send the old reply
        self._send(command, msg, key)
        self.tracker.start_from(command)  # rate limits restart from standstill
        self._log(kind, level, reason)
        self._report(level, reason, {"status": "stopped", "speed_mps": 0.0,
                                     "steering_angle_rad": float(command[1])})

    def _publish_plan(self, step: TrackingStep, odometry: OdometryFix) -> None:
        """Predicted and reference states as Paths, serialized here (see path_bytes).

        Only for topics someone listens to: in lockstep this work runs while the simulator
        computes the next step on the other core.
        """
        frame, stamp = odometry.frame_id, odometry.stamp
        dt = self.settings.step_time
        start = odometry.stamp_s
        if (step.mpc is not None and self.predicted_publisher.get_subscription_count()
                and np.all(np.isfinite(step.mpc.predicted_states))):
            states = step.mpc.predicted_states
            self.predicted_publisher.publish(path_bytes(
                states, frame, stamp, start + dt * np.arange(len(states))))
        if step.reference is not None and self.horizon_publisher.get_subscription_count():
            states = step.reference.states
            self.horizon_publisher.publish(path_bytes(
                states, frame, stamp, start + dt * np.arange(len(states))))

    def _report_step(
        self, step: TrackingStep, state: np.ndarray, latencies_ms: dict[str, float]
    ) -> None:
        """Diagnostics of a step, with the odometry -> command latencies of the node (ms)."""
        if step.mpc is not None and step.mpc.status.is_fallback:
            self.fallback_count += 1
        values = step_values(step, state, self.fallback_count)
        values.update(latencies_ms)
        level = STATUS_LEVELS.get(step.status, "warn")
        message = step.message or "tracking"
        if level != "ok":
            self._log(step.status, level, f"{step.status}: {message}")
        self._report(level, message, values)

    def _report(self, level: str, message: str, values: dict[str, Any]) -> None:
        """Keep the latest status; publish it unless one went out within diagnostics_period."""
        self._diagnostics = (level, message, {"fallback_count": self.fallback_count, **values})
        now = self.get_clock().now().nanoseconds
        period = self.parameters.values["diagnostics_period"]
        if self._diagnostics_sent_ns is None or (
            now - self._diagnostics_sent_ns >= period * 1e9 - 1e3
            or now < self._diagnostics_sent_ns  # the clock jumped back (sim time restarted)
        ):
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        level, message, values = self._diagnostics
        now = self.get_clock().now()
        self.diagnostics_publisher.publish(diagnostics_message(
            f"{self.get_fully_qualified_name()}: tracking", "mpc_tracker", level, message,
            values, now.to_msg(),
        ))
        self._diagnostics_sent_ns = now.nanoseconds
        self._diagnostics_sent_wall = time.monotonic()

    def _log(self, kind: str, level: str, text: str) -> None:
        """Log ``text`` unless a message of this ``kind`` went out within LOG_REPEAT s."""
        now = time.monotonic()
        if now - self._logged.get(kind, -math.inf) < LOG_REPEAT:
            return
        self._logged[kind] = now
        # rclpy ties a severity to each call site: one call per level.
        if level == "error":
            self.get_logger().error(text)
        else:
            self.get_logger().warning(text)

    def _on_idle(self) -> None:
        """Odometry watchdog (stop once it is older than odom_timeout); diagnostics >= 1 Hz."""
        last = self._last_odometry_ns
        timeout = self.parameters.values["odom_timeout"]
        if last is not None and self.command[0] != 0.0 and (
            self.get_clock().now().nanoseconds - last > timeout * 1e9
        ):
            self._stop(None, None, "silence", "warn",
                       f"no odometry for more than {timeout:g} s: stopping")
        if time.monotonic() - self._diagnostics_sent_wall >= IDLE_PERIOD:
            self._publish_diagnostics()

    def finish(self) -> None:
        """Final stop command before the node goes.

        Reliable delivery does not need the acknowledgement, which Fast DDS reports only
        after its next heartbeat (about 1 s here): wait for it a quarter second at most.
        """
        self.get_logger().info(
            f"odometry receive -> command publish over {self.latency.summary()}")
        self._send(np.array([0.0, self.command[1]]), None, None)
        started = time.monotonic()
        acknowledged = self.command_publisher.wait_for_all_acked(Duration(seconds=0.25))
        self.get_logger().info(
            f"sent the final stop command (acknowledged: {acknowledged}, "
            f"{time.monotonic() - started:.3f} s)"
        )


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run mpc_tracker controller``."""
    return run_node(Controller, args)


if __name__ == "__main__":
    raise SystemExit(main())
