# SPDX-License-Identifier: Apache-2.0
"""The controller node: odometry and a reference path in, one command per odometry out.

A page of glue around :class:`~mpc_tracker.control.loop.ControlLoop`, which decides what each
message gets (refusals, start, stop, repeats, the watchdog): this node converts messages with
:mod:`mpc_tracker.messages`, keeps the timers and publishes. Time is the node clock (sim time
under ``use_sim_time``) against the odometry's stamp, so the decisions are the offline loop's.
Every refusal sends a stop command (speed 0, steering held), a throttled log line and
diagnostics. Parameter changes are validated when set and take effect at the next odometry;
SIGINT/SIGTERM send a final stop command.

Commands go out as TwistStamped on ``cmd_vel``, AckermannDriveStamped on ``ackermann_cmd``, or
both (``command_type``), stamped in ``base_frame``. Paths come on ``reference_path`` or as
goals of Nav2's FollowPath action (:mod:`mpc_tracker.nodes.follow_path`), speed limits on
``speed_limit`` (nav2_msgs/SpeedLimit, as Nav2's controller_server takes them). ackermann_msgs
and nav2_msgs are optional: without them the node logs why and runs without that interface.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMessage
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.serialization import serialize_message

from mpc_tracker.analysis.latency_stats import LatencyHistogram
from mpc_tracker.bag.messages import BAG_MESSAGES, ReusedMessage
from mpc_tracker.control.loop import ControlLoop, Decision, Fix, PreparedPath, path_rebuild_needed
from mpc_tracker.control.step_record import (
    PARAMETERS,
    SILENCE,
    SPEED_LIMIT,
    UNREADABLE,
    StepRecord,
)
from mpc_tracker.control.step_record import STATUS_NAME as STEP_RECORD_NAME
from mpc_tracker.messages import (
    MessageBuilder,
    Status,
    command_twist,
    rclpy_types,
    stamp_parts,
)
from mpc_tracker.nodes.odometry_reader import read_odometry
from mpc_tracker.nodes.parameters import NodeParameters
from mpc_tracker.nodes.path_builder import PathBuilder
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.topics import (
    ACKERMANN_COMMAND,
    COMMAND_VELOCITY,
    DIAGNOSTICS,
    ODOMETRY,
    ODOMETRY_SUBSCRIPTION,
    PREDICTED_PATH,
    REFERENCE_HORIZON,
    REFERENCE_PATH,
    STEPS,
)
from mpc_tracker.topics import SPEED_LIMIT as SPEED_LIMIT_TOPIC

LOG_REPEAT = 2.0  # s between repeats of the same warning
IDLE_PERIOD = 1.0  # s (wall): diagnostics at least this often
WATCHDOG_CHECKS = 10  # watchdog checks per odom_timeout: a stop within 10 % of it
REPLACED = "a path on reference_path replaced the goal"  # the goal's error_msg

MESSAGES = MessageBuilder(rclpy_types)

try:  # optional interfaces: from apt, or built by `make setup` from interfaces/
    from ackermann_msgs.msg import AckermannDriveStamped
except ImportError as error:
    AckermannDriveStamped, ACKERMANN_MISSING = None, str(error)
try:
    from mpc_tracker.nodes.follow_path import FollowPathServer
except ImportError as error:
    FollowPathServer, FOLLOW_PATH_MISSING = None, str(error)
try:
    from nav2_msgs.msg import SpeedLimit
except ImportError as error:
    SpeedLimit, SPEED_LIMIT_MISSING = None, str(error)


class CommandWriter:
    """Serialized TwistStamped commands in one frame (plain CDR, the bytes rclpy would publish).

    One rosbags message changed in place (bag.messages.ReusedMessage): after a 20 ms sleep
    0.14 ms against 0.22 for a new rosbags message and 0.43 for rclpy's (microbenchmark).
    """

    def __init__(self, frame_id: str) -> None:
        self._reused = ReusedMessage(BAG_MESSAGES.twist_stamped(0, frame_id, 0.0, 0.0))
        message = self._reused.message
        self._stamp, self._twist = message.header.stamp, message.twist

    def serialize(self, stamp_ns: int, command: np.ndarray, wheelbase: float) -> bytes:
        """The command [v, alpha] stamped ``stamp_ns`` (see messages.command_twist)."""
        self._stamp.sec, self._stamp.nanosec = stamp_parts(stamp_ns)
        self._twist.linear.x, self._twist.angular.z = command_twist(command, wheelbase)
        return self._reused.serialize()


class Controller(Node):
    """LTV-MPC tracking of the GPS antenna point."""

    def __init__(self) -> None:
        super().__init__("controller")
        self.parameters = NodeParameters(self, "controller")
        values = self.parameters.values
        self.loop = ControlLoop(values)
        # Paths are built off the control path, in a worker process (started and warmed up
        # now): the previous one drives until the new is ready.
        self._path_builder = PathBuilder(dict(values))
        self._path_built = self.create_guard_condition(self._on_path_built)
        self._pending_path: Future | None = None
        self._pending_from_goal = False  # whether the pending path is a FollowPath goal's
        self._pending_data = self._tracked_data = b""  # serialized: the pending, the tracked
        self._pending_values: dict[str, Any] = {}  # what the pending path is built with
        self._pending_rebuild = False  # whether it is the tracked path, rebuilt for new values
        # Accepted changes the loop does not have yet: they wait for the path rebuilt with them.
        self._unapplied: dict[str, Any] = {}
        self._diagnostics: tuple[str, str, dict[str, Any]] = ("warn", "no odometry yet", {})
        self._diagnostics_sent_ns: int | None = None
        self._diagnostics_sent_wall = 0.0
        self._logged: dict[str, float] = {}
        self.latency = LatencyHistogram()  # every step's receive -> publish (ms)

        kind = values["command_type"]
        self.command_publisher = None if kind == "ackermann" else self.create_publisher(
            TwistStamped, COMMAND_VELOCITY.name, qos_profile(COMMAND_VELOCITY.qos))
        self.ackermann_publisher = None
        if kind != "twist" and AckermannDriveStamped is None:
            self.get_logger().error(f"command_type {kind}: ackermann_msgs is not installed "
                                    f"({ACKERMANN_MISSING}); sending no Ackermann commands")
        elif kind != "twist":
            self.ackermann_publisher = self.create_publisher(
                AckermannDriveStamped, ACKERMANN_COMMAND.name, qos_profile(ACKERMANN_COMMAND.qos))
        self.base_frame = values["base_frame"]
        self._command_writer = CommandWriter(self.base_frame)
        # The reports' publishers log no QoS or type mismatch: their subscribers do (rclpy's
        # and rclcpp's default), and each handler here is two more entities the executor
        # walks after every wake-up, before the odometry's callback.
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self.predicted_publisher = self.create_publisher(
            PathMessage, PREDICTED_PATH.name, qos_profile(PREDICTED_PATH.qos),
            event_callbacks=quiet)
        self.horizon_publisher = self.create_publisher(
            PathMessage, REFERENCE_HORIZON.name, qos_profile(REFERENCE_HORIZON.qos),
            event_callbacks=quiet)
        self.diagnostics_publisher = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos),
            event_callbacks=quiet)
        self.steps_publisher = self.create_publisher(
            DiagnosticArray, STEPS.name, qos_profile(STEPS.qos), event_callbacks=quiet)
        latched = values["path_durability"] == "transient_local"
        self.create_subscription(
            PathMessage, REFERENCE_PATH.name, self._on_path_bytes,
            qos_profile(REFERENCE_PATH.qos, transient_local=latched), raw=True,
        )
        # Raw, decoded here: bytes that do not decode get a stop instead of an executor error.
        self.create_subscription(
            Odometry, ODOMETRY.name, self._on_odometry, qos_profile(ODOMETRY_SUBSCRIPTION),
            raw=True,
            event_callbacks=SubscriptionEventCallbacks(matched=self._on_odometry_matched))
        # The watchdog runs on the steady clock: a stopped /clock (use_sim_time) or a clock
        # jump cannot silence it.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(
            values["odom_timeout"] / WATCHDOG_CHECKS, self._on_watchdog, clock=self._steady)
        self.create_timer(IDLE_PERIOD, self._on_idle, clock=self._steady)
        self.follow_path = None
        self._goal_started = 0.0  # steady s: when the active goal came (its odometry timeout)
        if FollowPathServer is None:
            self.get_logger().warning(f"nav2_msgs is not installed ({FOLLOW_PATH_MISSING}): "
                                      "no FollowPath action server, paths on reference_path only")
        else:
            self.follow_path = FollowPathServer(self, values["follow_path_action"],
                                                self._on_goal_path, self._halt)
        if SpeedLimit is None:
            self.get_logger().warning(f"nav2_msgs is not installed ({SPEED_LIMIT_MISSING}): "
                                      "no speed_limit subscription")
        else:
            self.create_subscription(SpeedLimit, SPEED_LIMIT_TOPIC.name, self._on_speed_limit,
                                     qos_profile(SPEED_LIMIT_TOPIC.qos))

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- inputs --------------------------------------------------------------------------
    def _on_path(self, msg: PathMessage | bytes, from_goal: bool = False) -> None:
        """Build the path's reference in the worker process; the newest one wins.

        A superseded path is not built at all if its build has not begun, and never taken.
        A path on reference_path while a FollowPath goal runs ends the goal or is dropped
        (``reference_path_during_goal``), said at WARN either way.
        """
        if not from_goal and self.follow_path is not None and self.follow_path.active:
            if not self.loop.topic_path_replaces_goal:
                self._log("topic_path", "warn", "a path on reference_path during a FollowPath "
                          "goal: ignored, the goal holds (reference_path_during_goal: ignore)")
                return
            self.get_logger().warning(
                f"{REPLACED}: the goal is aborted (reference_path_during_goal: replace; "
                "ignore keeps the goal)")
            self.follow_path.replaced(REPLACED)
        self._check_path_worker()
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        # With changes the tracked path waits for, even the tracked path re-sent is new.
        self._build_path(data, from_goal,
                         rebuild=self.loop.path_rebuild_needed(self.parameters.values))

    def _build_path(self, data: bytes, from_goal: bool, rebuild: bool, tracked: bool = False
                    ) -> None:
        """Submit a serialized path to the worker with the node's values (the newest wins).

        ``tracked``: it is the tracked path, rebuilt for new parameter values.
        """
        values = dict(self.parameters.values)
        self._pending_path = self._path_builder.build(data, values, rebuild=rebuild)
        self._pending_path.add_done_callback(self._wake_for_built_path)
        self._pending_data, self._pending_values = data, values
        self._pending_from_goal, self._pending_rebuild = from_goal, tracked

    def _on_goal_path(self, data: bytes) -> None:
        """A FollowPath goal's path, serialized: the same handling as a reference_path message.

        The loop reports on this goal only once its path is swapped in (goal_started).
        """
        self._goal_started = time.monotonic()
        self.loop.goal_started()
        self._on_path(data, from_goal=True)

    def _halt(self, reason: str) -> None:
        """Stop now and until a new path (a cancelled goal)."""
        self._answer(self.loop.halt(reason), None)

    def _on_path_bytes(self, data: bytes) -> None:
        """A path, still serialized: the worker process decodes it.

        rclpy's decoder held the executor 2.8 s for 100,000 poses.
        """
        self._on_path(bytes(data))

    def _check_path_worker(self) -> None:
        """A path worker process that died is replaced, with one log line."""
        replaced = self._path_builder.replace_if_dead()
        if replaced:
            self.get_logger().error(replaced)

    def _wake_for_built_path(self, _: Future) -> None:
        """A build ended (on the pool's thread): the executor swaps it in (_on_path_built)."""
        with contextlib.suppress(Exception):  # the node is being destroyed: nothing to swap
            self._path_built.trigger()

    def _on_path_built(self) -> None:
        """Swap in a path as soon as it is built, between two steps, as an odometry would.

        The first odometry after the build then drives on it; before, a path was taken only
        by the next odometry, so the one that came during its build was answered "waiting".
        """
        if self._pending_path is not None and self._pending_path.done():
            self._take_parameter_changes()
            self._take_prepared_path()

    def _take_prepared_path(self) -> None:
        """Swap in a path the worker finished (between two steps, so never mid-step)."""
        self._swap_prepared_path()
        self._rebuild_for_parameters()

    def _swap_prepared_path(self) -> None:
        self._check_path_worker()
        pending = self._pending_path
        if pending is None or not pending.done():
            return
        self._pending_path = None
        try:
            prepared = pending.result()
        except BrokenProcessPool:  # the worker died building it: said by _check_path_worker
            if self._pending_from_goal and self.follow_path is not None:
                self.follow_path.path_refused("the path worker process died building the path")
            return
        except Exception as error:  # a bug in path handling must not stop the controller
            self._log("path", "error", f"reference path could not be built: {error!r}")
            return
        if prepared is not None:
            self._path_builder.swapped_in()
            self._tracked_data = self._pending_data
        goal = self._pending_from_goal
        if prepared is not None and self._unapplied and not path_rebuild_needed(
                self._pending_values, self.parameters.values):
            outcome = self._apply_parameters(prepared, goal)  # built with them: both swapped in
        elif prepared is None:
            outcome = self.loop.unchanged(goal)
        else:
            outcome = self.loop.use_path(prepared, goal=goal)
        if outcome.accepted:
            if outcome.changed:
                self.get_logger().info(outcome.message)
        else:
            self._log("path", "warn", outcome.message)
            if self._pending_from_goal and self.follow_path is not None:
                self.follow_path.path_refused(outcome.message)

    def _take_parameter_changes(self) -> None:
        """Apply accepted changes; those the path depends on with the path rebuilt with them.

        A change that needs the tracked path rebuilt (ControlLoop.path_rebuild_needed) has it
        built in the worker like a new path, and the loop drives on meanwhile with the previous
        path and the previous values: the new values and the rebuilt path are swapped in
        together between two steps, as a replan (_take_prepared_path). Keeping the old MPC
        settings until then keeps the reference and the MPC's model and limits from the same
        values (a new wheelbase or speed limit with a path built for the old one would not),
        and the change one event, recorded when it took effect, that replays as it was applied.
        """
        changes = self.parameters.take_changes()
        if not changes:
            return
        self._unapplied.update(changes)
        self._rebuild_for_parameters()

    def _rebuild_for_parameters(self) -> None:
        """Changes not applied yet: applied now when the tracked path does not depend on them.

        Else the tracked path is submitted to the worker with them, unless a build with them
        is under way. A build under way for other values is dropped (a rebuild) or submitted
        again with these (a new path).
        """
        if not self._unapplied:
            return
        values = self.parameters.values
        if self._pending_path is not None and path_rebuild_needed(self._pending_values, values):
            if self._pending_rebuild:
                self._pending_path = None  # built below again if these need it
            else:
                self._build_path(self._pending_data, self._pending_from_goal, rebuild=True)
        if not self.loop.path_rebuild_needed(values) or not self._tracked_data:
            self._apply_parameters(None)
        elif self._pending_path is None:
            self._build_path(self._tracked_data, False, rebuild=True, tracked=True)
            self.get_logger().info(
                "rebuilding the path in the worker for " + ", ".join(sorted(self._unapplied))
                + ": the previous path and parameters drive until it is ready")

    def _apply_parameters(self, prepared: PreparedPath | None, goal: bool = False) -> Any:
        """Give the loop the node's values (with ``prepared``, the path built with them).

        ``goal``: ``prepared`` is the path of the FollowPath goal that came last.
        """
        changes, self._unapplied = self._unapplied, {}
        outcome = self.loop.set_parameters(self.parameters.values, prepared, goal)
        self._record(StepRecord(self.get_clock().now().nanoseconds, None,
                                self.loop.path_stamp_ns, PARAMETERS,
                                json.dumps(changes, sort_keys=True)))
        if "odom_timeout" in changes:
            self._watchdog.cancel()
            self._watchdog = self.create_timer(
                self.parameters.values["odom_timeout"] / WATCHDOG_CHECKS, self._on_watchdog,
                clock=self._steady)
        applied = "parameters applied: " + ", ".join(
            f"{k}={v}" for k, v in sorted(changes.items()))
        geometry = getattr(getattr(prepared, "reference", None), "path", None)
        if geometry is not None:  # swapped in with the path built with them
            applied += f"; path built with them: {len(geometry.s)} samples over " \
                       f"{float(geometry.length):.4g} m"
        self.get_logger().info(applied)
        return outcome

    def _on_speed_limit(self, msg: Any) -> None:
        """A SpeedLimit: the loop takes it from the next step (a record), or refuses it."""
        now_ns = self.get_clock().now().nanoseconds
        outcome = self.loop.receive_speed_limit(msg.speed_limit, msg.percentage, now_ns * 1e-9)
        if not outcome.accepted:
            self._log("speed_limit", "warn", outcome.message)
            return
        self._record(StepRecord(now_ns, None, self.loop.path_stamp_ns, SPEED_LIMIT,
                                speed_limit=float(msg.speed_limit),
                                percentage=bool(msg.percentage)))
        self.get_logger().info(outcome.message)

    def _on_odometry_matched(self, status: Any) -> None:
        """Log each change of the odometry publishers this subscription is connected to.

        DDS connects each side on its own: a publisher can see this subscription before this
        subscription takes the publisher's messages. The line says when it does (a replay
        or a test can start then), and a QoS that never matches shows as no line at all.
        """
        count = int(status.current_count)
        self.get_logger().info(
            f"odom: {count} publisher{'' if count == 1 else 's'} connected")

    def _on_odometry(self, data: bytes, info: dict[str, int]) -> None:
        """Answer one serialized Odometry; ``info`` is the middleware's message info.

        Its ``received_timestamp`` (system clock, ns) is when DDS handed the message to this
        process, before the executor got to it: the start of the reported latency.
        """
        called = time.perf_counter()
        try:
            fix = read_odometry(data, lambda: Odometry)
        except RuntimeError as error:  # rclpy's RMWError: the bytes are no Odometry
            self._answer(self.loop.unreadable(str(error).split(", at ")[0]), None)
            self._record(StepRecord(self.get_clock().now().nanoseconds, None,
                                    self.loop.path_stamp_ns, UNREADABLE))
            return
        self._take_parameter_changes()
        idle_worker = self._pending_path is None and not self._unapplied
        if not idle_worker:  # a path or a rebuild may be ready: swapped in before this step
            self._take_prepared_path()
        now_ns = self.get_clock().now().nanoseconds
        decision = self.loop.receive_odometry(fix, now_ns * 1e-9, received=time.monotonic())
        self._answer(decision, fix)
        published_ns, callback_s = time.time_ns(), time.perf_counter() - called
        # Everything below happens after the command is out. The loop has just heard the
        # sensor, so the next watchdog check is due a check period from now: while odometry
        # comes more often, the watchdog does not wake the executor at all.
        self._watchdog.reset()
        if idle_worker:  # nothing to swap in: the worker's liveness check can wait till now
            self._check_path_worker()
        if decision.repeated:
            return
        if decision.step is None:
            self._record(StepRecord(now_ns, fix, self.loop.path_stamp_ns))
            return
        latencies = {"callback_to_publish_ms": 1e3 * callback_s}
        if info.get("received_timestamp", 0) > 0:  # an RMW may leave it unset (0)
            latencies["receive_to_publish_ms"] = 1e-6 * (
                published_ns - info["received_timestamp"])
            self.latency.add(latencies["receive_to_publish_ms"])
        self._publish_plan(decision, fix)
        self._record(StepRecord(now_ns, fix, self.loop.path_stamp_ns))
        self._report(decision.level, decision.message, {**decision.values, **latencies})

    def _record(self, record: StepRecord) -> None:
        """Publish what this step decided on (see control.step_record)."""
        status = Status("ok", STEP_RECORD_NAME, "", "mpc_tracker", record.values())
        self.steps_publisher.publish(MESSAGES.diagnostics(record.now_ns, [status]))

    # -- outputs -------------------------------------------------------------------------
    def _answer(self, decision: Decision, fix: Fix | None) -> None:
        """Send the decision's command (stamped as the odometry, else now); report it."""
        if decision.command is not None:
            self._send(decision.command, fix, decision)
        if decision.repeated:
            return
        if self.follow_path is not None and self.follow_path.active:
            self.follow_path.report(self.loop.goal_report(decision))
        if decision.reason:
            self._log(decision.reason, decision.level,
                      decision.message if decision.step is None
                      else f"{decision.reason}: {decision.message}")
        if decision.step is None:
            self._report(decision.level, decision.message, decision.values)

    def _send(self, command: np.ndarray, fix: Fix | None, decision: Decision | None = None
              ) -> None:
        """The command stamped as the odometry it answers (else now), in base_frame.

        The decision's planned rates (AckermannDrive's) are read only for that message.
        """
        stamp_ns = fix.stamp_ns if fix is not None else self.get_clock().now().nanoseconds
        if self.command_publisher is not None:
            self.command_publisher.publish(self._command_writer.serialize(
                stamp_ns, command, self.loop.settings.geometry.wheelbase))
        if self.ackermann_publisher is not None:
            rates = (0.0, 0.0, 0.0) if decision is None else decision.rates
            self.ackermann_publisher.publish(
                MESSAGES.ackermann(stamp_ns, self.base_frame, command, rates))

    def _publish_plan(self, decision: Decision, fix: Fix) -> None:
        """Predicted and reference states as Paths, only for topics someone listens to."""
        step = decision.step
        dt = self.loop.settings.step_time
        start_ns = fix.stamp_ns
        if (step.mpc is not None and self.predicted_publisher.get_subscription_count()
                and np.all(np.isfinite(step.mpc.predicted_states))):
            states = step.mpc.predicted_states
            self.predicted_publisher.publish(self._path(states, fix.frame_id, start_ns, dt))
        if step.reference is not None and self.horizon_publisher.get_subscription_count():
            states = step.reference.states
            self.horizon_publisher.publish(self._path(states, fix.frame_id, start_ns, dt))

    @staticmethod
    def _path(states: np.ndarray, frame_id: str, start_ns: int, step_time: float) -> Any:
        stamps = [start_ns + int(round(k * step_time * 1e9)) for k in range(len(states))]
        return MESSAGES.path(start_ns, frame_id, states, stamps)

    def _report(self, level: str, message: str, values: dict[str, Any]) -> None:
        """Keep the latest status; publish it unless one went out within diagnostics_period."""
        self._diagnostics = (level, message,
                             {"fallback_count": self.loop.fallback_count, **values})
        now = self.get_clock().now().nanoseconds
        period = self.parameters.values["diagnostics_period"]
        if self._diagnostics_sent_ns is None or (
            now - self._diagnostics_sent_ns >= period * 1e9 - 1e3
            or now < self._diagnostics_sent_ns  # the clock jumped back (sim time restarted)
        ):
            self._publish_diagnostics()

    def _publish_diagnostics(self) -> None:
        level, message, values = self._diagnostics
        now = self.get_clock().now().nanoseconds
        status = Status(level, f"{self.get_fully_qualified_name()}: tracking", message,
                        "mpc_tracker", values)
        self.diagnostics_publisher.publish(MESSAGES.diagnostics(now, [status]))
        self._diagnostics_sent_ns = now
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

    def _on_watchdog(self) -> None:
        """Stop a moving robot once no odometry came for odom_timeout (the loop decides)."""
        stop = self.loop.watchdog(time.monotonic())
        if stop is not None:
            self._answer(stop, None)
            self._record(StepRecord(self.get_clock().now().nanoseconds, None,
                                    self.loop.path_stamp_ns, SILENCE))
        elif (self.follow_path is not None and self.follow_path.active
              and self.loop.odometry_silent(time.monotonic(), self._goal_started)):
            self.follow_path.report(self.loop.goal_report(self.loop.silence_stop()))

    def _on_idle(self) -> None:
        """Diagnostics at least every IDLE_PERIOD, also while no odometry comes."""
        if time.monotonic() - self._diagnostics_sent_wall >= IDLE_PERIOD:
            self._publish_diagnostics()

    def finish(self) -> None:
        """Final stop command before the node goes.

        Reliable delivery does not need the acknowledgement, which Fast DDS reports only
        after its next heartbeat (about 1 s here): wait for it a quarter second at most.
        """
        self.get_logger().info(
            f"odometry receive -> command publish over {self.latency.summary()}")
        self._send(self.loop.final_stop(), None)
        if self.follow_path is not None:
            self.follow_path.close()
        self._path_builder.close()
        started = time.monotonic()
        acknowledged = all(
            publisher.wait_for_all_acked(Duration(seconds=0.25))
            for publisher in (self.command_publisher, self.ackermann_publisher)
            if publisher is not None)
        self.get_logger().info(
            f"sent the final stop command (acknowledged: {acknowledged}, "
            f"{time.monotonic() - started:.3f} s)"
        )


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run mpc_tracker controller``."""
    return run_node(Controller, args)


if __name__ == "__main__":
    raise SystemExit(main())
