# SPDX-License-Identifier: Apache-2.0
"""The controller node: odometry and a reference path in, one command per odometry out.

A page of glue around :class:`~mpc_tracker.control.control_loop.ControlLoop`, which decides what
each message gets (refusals, start, stop, repeats, the watchdog): this node converts messages
with :mod:`mpc_tracker.messages`, keeps the timers and publishes. Time is the node clock (sim
time under ``use_sim_time``) against the odometry's stamp, so the decisions are the offline
loop's. Every refusal sends a stop command (speed 0, steering held), a throttled log line and
diagnostics. Parameter changes are validated when set and take effect at the next odometry;
SIGINT/SIGTERM send a final stop command.

Commands go out as TwistStamped on ``cmd_vel`` (stamped in ``base_frame``), unstamped Twist on
``cmd_vel`` (Jazzy's Nav2 convention), AckermannDriveStamped on ``ackermann_cmd``, or
TwistStamped and Ackermann (``command_type``); one INFO line at start names what goes out.
Paths come on ``reference_path`` or as goals of Nav2's FollowPath action
(:mod:`mpc_tracker.nodes.follow_path`), speed limits on ``speed_limit`` (nav2_msgs/SpeedLimit,
as Nav2's controller_server takes them), and with
``use_costmap`` the costmap the plan is checked against on ``local_costmap/costmap``
(nav_msgs/OccupancyGrid, in the path's frame). ackermann_msgs and nav2_msgs are optional:
without them the node logs why and runs without that interface.

With ``lifecycle: true`` it is a managed node (ROS 2 lifecycle, as Nav2's servers): it starts
unconfigured, its configure transition checks the parameters and creates the topics, timers
and FollowPath server, activate drives, deactivate sends one stop command and goes silent
(goals rejected), cleanup destroys it all. See docs/nodes.md, "Managed lifecycle".
"""

from __future__ import annotations

import contextlib
import math
import time
import traceback
from concurrent.futures import Future
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid, Odometry
from nav_msgs.msg import Path as PathMessage
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.serialization import serialize_message

from mpc_tracker.analysis.latency_histogram import LatencyHistogram
from mpc_tracker.bag.serialization import BAG_MESSAGES, ReusedMessage
from mpc_tracker.control.control_loop import ControlLoop, Decision, Fix
from mpc_tracker.control.path_updates import Answer as PathAnswer
from mpc_tracker.control.path_updates import PathUpdates
from mpc_tracker.control.step_record import SILENCE, UNREADABLE, StepRecord
from mpc_tracker.control.step_record import STATUS_NAME as STEP_RECORD_NAME
from mpc_tracker.messages import (
    MessageBuilder,
    Status,
    command_twist,
    rclpy_types,
    stamp_parts,
)
from mpc_tracker.nodes.costmap_inputs import (
    COSTMAP_FIELDS,
    UPDATE_FIELDS,
    CostmapInputs,
)
from mpc_tracker.nodes.fastdds_profiles import CONTROLLER_PROFILES
from mpc_tracker.nodes.lifecycle import refuse_unavailable_transitions
from mpc_tracker.nodes.odometry_reader import read_odometry
from mpc_tracker.nodes.parameters import NodeParameters
from mpc_tracker.nodes.path_builder import PathBuilder
from mpc_tracker.nodes.qos import qos_profile, unacknowledged
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.params import ParameterError
from mpc_tracker.topics import (
    ACKERMANN_COMMAND,
    COMMAND_VELOCITY_UNSTAMPED,
    DIAGNOSTICS,
    ODOMETRY,
    ODOMETRY_SUBSCRIPTION,
    PREDICTED_PATH,
    REFERENCE_HORIZON,
    REFERENCE_PATH,
    STEPS,
    command_specs,
)
from mpc_tracker.topics import SPEED_LIMIT as SPEED_LIMIT_TOPIC

LOG_REPEAT = 2.0  # s between repeats of the same warning
IDLE_PERIOD = 1.0  # s (wall): diagnostics at least this often
WATCHDOG_CHECKS = 10  # watchdog checks per odom_timeout: a stop within 10 % of it
REPLACED = "a path on reference_path replaced the goal"  # the goal's error_msg
DEACTIVATED = "controller deactivated"  # the stop's reason and a running goal's error_msg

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
    from map_msgs.msg import OccupancyGridUpdate
except ImportError as error:
    OccupancyGridUpdate, GRID_UPDATE_MISSING = None, str(error)
try:
    from tf2_msgs.msg import TFMessage
except ImportError as error:
    TFMessage, TF_MISSING = None, str(error)
try:
    from nav2_msgs.msg import SpeedLimit
except ImportError as error:
    SpeedLimit, SPEED_LIMIT_MISSING = None, str(error)


class CommandWriter:
    """Commands as the CDR bytes rclpy would publish: TwistStamped in one frame, or Twist.

    One rosbags message changed in place (bag.serialization.ReusedMessage): after a 20 ms sleep
    0.14 ms against 0.22 for a new rosbags message and 0.43 for rclpy's (microbenchmark).
    """

    def __init__(self, frame_id: str, stamped: bool) -> None:
        self._reused = ReusedMessage(BAG_MESSAGES.twist_stamped(0, frame_id, 0.0, 0.0)
                                     if stamped else BAG_MESSAGES.twist(0.0, 0.0, 0.0))
        message = self._reused.message
        self._stamp = message.header.stamp if stamped else None
        self._twist = message.twist if stamped else message

    def serialize(self, stamp_ns: int, command: np.ndarray, wheelbase: float) -> bytes:
        """The command [v, alpha], stamped ``stamp_ns`` if stamped (messages.command_twist)."""
        if self._stamp is not None:
            self._stamp.sec, self._stamp.nanosec = stamp_parts(stamp_ns)
        self._twist.linear.x, self._twist.angular.z = command_twist(command, wheelbase)
        return self._reused.serialize()


class Controller(LifecycleNodeMixin, Node):
    """LTV-MPC tracking of the GPS antenna point.

    One code path for both ways to run it: unmanaged (``lifecycle: false``) it configures and
    activates itself at start, as a plain node; managed it waits in rclpy's lifecycle state
    machine for those transitions (:meth:`on_configure` and the others call the same methods).
    """

    def __init__(self) -> None:
        Node.__init__(self, "controller")
        self.parameters = NodeParameters(self, "controller", deferred=True)
        self.managed = bool(self.parameters.value("lifecycle"))
        LifecycleNodeMixin.__init__(self, enable_communication_interface=self.managed)
        self.latency = LatencyHistogram()  # every step's receive -> publish (ms)
        self._configured = self._active = False
        self.follow_path = None
        self._own_publishers: list[Any] = []
        self._own_subscriptions: list[Any] = []
        self._own_timers: list[Any] = []
        self._costmap_inputs: CostmapInputs | None = None
        if self.managed:
            refuse_unavailable_transitions(self)
            self.get_logger().info("managed (lifecycle: true): unconfigured until its "
                                   "configure and activate transitions")
        else:
            self._configure()  # a bad parameter: ParameterError, one line and exit code 2
            self._activate()

    # -- lifecycle -----------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Read and check the parameters, then create topics, timers and the action server."""
        try:
            self._configure()
        except ParameterError as error:
            self.get_logger().error(f"configure failed: {error}; still unconfigured")
            return TransitionCallbackReturn.FAILURE
        except Exception:  # noqa: BLE001 - a fault, not an input: its traceback, then on_error
            self.get_logger().error(f"configure raised:\n{traceback.format_exc()}")
            return TransitionCallbackReturn.ERROR
        self.get_logger().info("configured: inactive, no commands until activated")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Publish and take FollowPath goals: the controller drives."""
        self._activate(state)
        self.get_logger().info("activated: driving")
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """One stop command, then silence; a running goal is aborted."""
        self._deactivate(state)
        self.get_logger().info("deactivated: stopped, no commands until activated")
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Destroy what configure made; the parameters stay."""
        self._release()
        self.get_logger().info("cleaned up: unconfigured")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any state: a stop command if active, then destroy what configure made."""
        self.finish()
        self.get_logger().info(f"shut down from '{state.label}': finalized")
        return TransitionCallbackReturn.SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised: destroy what was made, back to unconfigured."""
        self.get_logger().error(f"a lifecycle transition from '{state.label}' raised: "
                                "releasing everything, unconfigured")
        self._active = False
        self._release()
        return TransitionCallbackReturn.SUCCESS

    def _configure(self) -> None:
        """Everything but the parameters: the loop, the path worker, topics, timers, server.

        The parameters are checked first (ParameterError), so a bad one leaves nothing made.
        """
        values = self.parameters.read()
        self.loop = ControlLoop(values)
        try:
            self._create(values)
        except BaseException:
            self._release()
            raise
        self._configured = True

    def _create(self, values: dict[str, Any]) -> None:
        # Paths are built off the control path, in a worker process (started and warmed up
        # now): the previous one drives until the new is ready.
        self._path_builder = PathBuilder(dict(values))
        self.path_updates: PathUpdates[bytes] = PathUpdates(self.loop, self._path_builder)
        self._path_built = self.create_guard_condition(self._on_path_built)
        self._watched: Future | None = None  # the build whose end wakes the executor
        self._diagnostics: tuple[str, str, dict[str, Any]] = ("warn", "no odometry yet", {})
        self._diagnostics_sent_ns: int | None = None
        self._diagnostics_sent_wall = 0.0
        self._logged: dict[str, float] = {}

        # Lifecycle publishers: silent until activated (unmanaged: at once), as Nav2's.
        publisher = self.create_lifecycle_publisher
        self.base_frame = values["base_frame"]
        self._create_command_publishers(values["command_type"])
        # The reports' publishers log no QoS or type mismatch: their subscribers do (rclpy's
        # and rclcpp's default), and each handler here is two more entities the executor
        # walks after every wake-up, before the odometry's callback.
        quiet = PublisherEventCallbacks(use_default_callbacks=False)
        self.predicted_publisher = publisher(
            PathMessage, PREDICTED_PATH.name, qos_profile(PREDICTED_PATH.qos),
            event_callbacks=quiet)
        self.horizon_publisher = publisher(
            PathMessage, REFERENCE_HORIZON.name, qos_profile(REFERENCE_HORIZON.qos),
            event_callbacks=quiet)
        self.diagnostics_publisher = publisher(
            DiagnosticArray, DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos),
            event_callbacks=quiet)
        self.steps_publisher = publisher(
            DiagnosticArray, STEPS.name, qos_profile(STEPS.qos), event_callbacks=quiet)
        self._own_publishers = [p for p in (
            self.command_publisher, self.ackermann_publisher, self.predicted_publisher,
            self.horizon_publisher, self.diagnostics_publisher, self.steps_publisher)
            if p is not None]
        latched = values["path_durability"] == "transient_local"
        subscriptions = self._own_subscriptions
        subscriptions.append(self.create_subscription(
            PathMessage, REFERENCE_PATH.name, self._on_path_bytes,
            qos_profile(REFERENCE_PATH.qos, transient_local=latched), raw=True,
        ))
        # Raw, decoded here: bytes that do not decode get a stop instead of an executor error.
        subscriptions.append(self.create_subscription(
            Odometry, ODOMETRY.name, self._on_odometry, qos_profile(ODOMETRY_SUBSCRIPTION),
            raw=True,
            event_callbacks=SubscriptionEventCallbacks(matched=self._on_odometry_matched)))
        # The watchdog runs on the steady clock: a stopped /clock (use_sim_time) or a clock
        # jump cannot silence it.
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._watchdog = self.create_timer(
            values["odom_timeout"] / WATCHDOG_CHECKS, self._on_watchdog, clock=self._steady)
        self._own_timers.append(self.create_timer(IDLE_PERIOD, self._on_idle, clock=self._steady))
        self._goal_started = 0.0  # steady s: when the active goal came (its odometry timeout)
        if FollowPathServer is None:
            self.get_logger().warning(f"nav2_msgs is not installed ({FOLLOW_PATH_MISSING}): "
                                      "no FollowPath action server, paths on reference_path only")
        else:
            self.follow_path = FollowPathServer(self, values["follow_path_action"],
                                                self._on_goal_path, self._halt,
                                                accepting=not self.managed)
        if SpeedLimit is None:
            self.get_logger().warning(f"nav2_msgs is not installed ({SPEED_LIMIT_MISSING}): "
                                      "no speed_limit subscription")
        else:
            subscriptions.append(self.create_subscription(
                SpeedLimit, SPEED_LIMIT_TOPIC.name, self._on_speed_limit,
                qos_profile(SPEED_LIMIT_TOPIC.qos)))
        if values["use_costmap"]:
            if OccupancyGridUpdate is None:
                self.get_logger().warning(
                    f"map_msgs is not installed ({GRID_UPDATE_MISSING}): costmap updates are "
                    "not read (set Nav2's always_send_full_costmap: true)")
            # A costmap in another frame than the path's (Nav2's local one: odom) is placed
            # through /tf; without tf2_msgs only a costmap in the path's frame is usable.
            if TFMessage is None:
                self.get_logger().warning(f"tf2_msgs is not installed ({TF_MISSING}): a "
                                          "costmap in another frame than the path's stops")
            # Kept by readers no executor waits on, taken between steps (costmap_inputs.py).
            self._costmap_inputs = CostmapInputs(self, OccupancyGrid, OccupancyGridUpdate,
                                                 TFMessage)

    def _create_command_publishers(self, command_type: str) -> None:
        """The publishers of ``command_type`` (topics.command_specs); one line saying what.

        Said at INFO: ``twist`` meant TwistStamped before twist_stamped existed, so a
        parameter file from then now gets unstamped Twist (docs/nav2.md, the migration).
        """
        specs = command_specs(command_type)
        self.command_publisher = self.ackermann_publisher = None
        self._command_type = command_type
        self._velocity_type = next(  # cmd_vel's type; "" without cmd_vel (ackermann)
            (s.message_type for s in specs if s != ACKERMANN_COMMAND), "")
        self._mismatched: set[tuple[str, str]] = set()  # (node, type) warned about
        self._mismatch_seen: set[tuple[str, str]] = set()  # at the last check
        self._command_writer = CommandWriter(self.base_frame,
                                             COMMAND_VELOCITY_UNSTAMPED not in specs)
        sent = []
        for spec in specs:
            if spec == ACKERMANN_COMMAND and AckermannDriveStamped is None:
                self.get_logger().error(f"command_type {command_type}: ackermann_msgs is not "
                                        f"installed ({ACKERMANN_MISSING}); sending no "
                                        "Ackermann commands")
                continue
            # A lifecycle publisher: silent until activated (unmanaged: at once).
            publisher = self.create_lifecycle_publisher(rclpy_types(spec.message_type),
                                                        spec.name, qos_profile(spec.qos))
            if spec == ACKERMANN_COMMAND:
                self.ackermann_publisher = publisher
            else:
                self.command_publisher = publisher
            sent.append(f"{spec.message_type} on {publisher.topic_name}")
        unstamped = (" (unstamped, no header: twist_stamped sends TwistStamped)"
                     if COMMAND_VELOCITY_UNSTAMPED in specs else "")
        self.get_logger().info(f"command_type {command_type}: sending "
                               f"{' and '.join(sent) or 'no commands'}{unstamped}")

    def _activate(self, state: LifecycleState | None = None) -> None:
        """Publishers on, goals taken, odometry answered."""
        for publisher in self._own_publishers:
            publisher.on_activate(state)
        if self.follow_path is not None:
            self.follow_path.set_accepting(True)
        self._active = True

    def _deactivate(self, state: LifecycleState | None = None) -> None:
        """One stop command (speed 0, steering held) while the publishers are on, then off.

        A running goal ends aborted ("controller deactivated") and its path is not driven
        again; a path from reference_path is kept and driven again once activated.
        """
        if self.follow_path is not None:
            self.follow_path.set_accepting(False)
            if self.follow_path.active:
                self.follow_path.abort(DEACTIVATED)
                self._halt(DEACTIVATED)
            else:
                self._answer(self.loop.pause(DEACTIVATED), None)
        else:
            self._answer(self.loop.pause(DEACTIVATED), None)
        self._active = False
        for publisher in self._own_publishers:
            publisher.on_deactivate(state)

    def _release(self, wait_for: float = 0.0) -> None:
        """Destroy what configure made (also a partly made set); the parameters stay.

        ``wait_for``: seconds to wait for the command subscribers' acknowledgement of the last
        command first (the final stop), while the worker processes end.
        """
        if self.follow_path is not None:
            self.follow_path.close()
            self.follow_path = None
        builder = getattr(self, "_path_builder", None)
        if builder is not None:
            builder.close()
            self._path_builder = None
        if wait_for > 0.0:
            started = time.monotonic()
            acknowledged = unacknowledged(
                (self.command_publisher, self.ackermann_publisher), wait_for) is None
            self.get_logger().info(
                f"sent the final stop command (acknowledged: {acknowledged}, "
                f"{time.monotonic() - started:.3f} s)"
            )
        for publisher in self._own_publishers:
            self.destroy_lifecycle_publisher(publisher)
        for subscription in self._own_subscriptions:
            self.destroy_subscription(subscription)
        if self._costmap_inputs is not None:
            self._costmap_inputs.close()
            self._costmap_inputs = None
        watchdog = getattr(self, "_watchdog", None)
        for timer in [*self._own_timers, *([watchdog] if watchdog is not None else [])]:
            self.destroy_timer(timer)
        guard = getattr(self, "_path_built", None)
        if guard is not None:
            self.destroy_guard_condition(guard)
        self._own_publishers, self._own_subscriptions, self._own_timers = [], [], []
        self._watchdog = self._path_built = None
        self._configured = False

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    # -- inputs --------------------------------------------------------------------------
    def _on_path(self, msg: PathMessage | bytes, from_goal: bool = False) -> None:
        """Build the path's reference in the worker process; the newest one wins.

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
        data = msg if isinstance(msg, bytes) else serialize_message(msg)
        self._carry_out(self.path_updates.path_arrived(data, from_goal, self.parameters.values))
        self._watch_pending()

    def _on_goal_path(self, data: bytes) -> None:
        """A FollowPath goal's path, serialized: the same handling as a reference_path message.

        The loop reports on this goal only once its path is swapped in (goal_started).
        """
        self._goal_started = time.monotonic()
        self.loop.goal_started()
        self._on_path(data, from_goal=True)

    def _halt(self, reason: str) -> None:
        """Stop now and until a new path (a cancelled goal); its path is never driven."""
        self._answer(self.loop.halt(reason), None)
        self._carry_out(self.path_updates.goal_cancelled(self.parameters.values, self._now_ns()))
        self._watch_pending()

    def _on_path_bytes(self, data: bytes) -> None:
        """A path, still serialized: the worker process decodes it.

        rclpy's decoder held the executor 2.8 s for 100,000 poses.
        """
        self._on_path(bytes(data))

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _watch_pending(self) -> None:
        """The build under way wakes the executor when it ends (_on_path_built)."""
        pending = self.path_updates.pending
        if pending is not None and pending is not self._watched:
            self._watched = pending
            pending.add_done_callback(self._wake_for_built_path)

    def _wake_for_built_path(self, _: Future) -> None:
        """A build ended (on the pool's thread): the executor swaps it in (_on_path_built)."""
        with contextlib.suppress(Exception):  # the node is being destroyed: nothing to swap
            self._path_built.trigger()

    def _on_path_built(self) -> None:
        """Swap in a path as soon as it is built, between two steps, as an odometry would.

        The first odometry after the build then drives on it; before, a path was taken only
        by the next odometry, so the one that came during its build was answered "waiting".
        """
        pending = self.path_updates.pending
        if pending is not None and pending.done():
            self._take_path_updates()

    def _take_path_updates(self) -> None:
        """Accepted parameter changes, then a finished build: both between two steps."""
        values, now_ns = self.parameters.values, self._now_ns()
        self._carry_out(self.path_updates.parameters_changed(
            self.parameters.take_changes(), values, now_ns))
        self._carry_out(self.path_updates.take_ready(values, now_ns))
        self._watch_pending()

    def _carry_out(self, answer: PathAnswer) -> None:
        """The path updates' answer: log lines, a goal's refusal, step records, timers."""
        for notice in answer.notices:
            if notice.throttle:
                self._log(notice.throttle, notice.level, notice.text)
            elif notice.level == "error":
                self.get_logger().error(notice.text)
            elif notice.level == "warn":
                self.get_logger().warning(notice.text)
            else:
                self.get_logger().info(notice.text)
        if answer.refused_goal and self.follow_path is not None:
            self.follow_path.path_refused(answer.refused_goal)
        for record in answer.records:
            self._record(record)
        if "odom_timeout" in answer.applied:
            self.destroy_timer(self._watchdog)
            self._watchdog = self.create_timer(
                self.parameters.values["odom_timeout"] / WATCHDOG_CHECKS, self._on_watchdog,
                clock=self._steady)

    def _on_speed_limit(self, msg: Any) -> None:
        """A SpeedLimit: the loop takes it from the next step (a record), or refuses it."""
        now_ns = self.get_clock().now().nanoseconds
        outcome = self.loop.receive_speed_limit(msg.speed_limit, msg.percentage, now_ns)
        if outcome.record is None:
            self._log("speed_limit", "warn", outcome.message)
            return
        self._record(outcome.record)
        self.get_logger().info(outcome.message)

    def _take_costmap_inputs(self) -> None:
        """The costmaps, updates and transforms that came since the last step, in order."""
        inputs = self._costmap_inputs
        if inputs is None:
            return
        for kind, fields in inputs.take():
            if kind == COSTMAP_FIELDS:  # the costmap the next plans are checked against
                outcome = self.loop.receive_costmap(**fields)
                if not outcome.accepted:
                    self._log("costmap_refused", "warn", outcome.message)
                elif outcome.message:
                    self.get_logger().info(outcome.message)
            elif kind == UPDATE_FIELDS:  # changed cells of the costmap in force
                outcome = self.loop.receive_costmap_update(**fields)
                if not outcome.accepted:
                    self._log("costmap_update_refused", "warn", outcome.message)
            else:  # a transform that places a costmap in another frame under the plan
                problem = self.loop.receive_transform(**fields)
                if problem:
                    self._log("transform_refused", "warn", problem)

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
        if not self._active:  # inactive (lifecycle): no step, so no command to remember
            return
        called = time.perf_counter()
        try:
            fix = read_odometry(data, lambda: Odometry)
        except RuntimeError as error:  # rclpy's RMWError: the bytes are no Odometry
            self._answer(self.loop.unreadable(str(error).split(", at ")[0]), None)
            self._record(StepRecord(self.get_clock().now().nanoseconds, None,
                                    self.loop.path_stamp_ns, UNREADABLE))
            return
        changes = self.parameters.take_changes()
        idle_worker = self.path_updates.idle and not changes
        if not idle_worker:  # a path or a rebuild may be ready: swapped in before this step
            values, now_ns = self.parameters.values, self._now_ns()
            self._carry_out(self.path_updates.parameters_changed(changes, values, now_ns))
            self._carry_out(self.path_updates.take_ready(values, now_ns))
            self._watch_pending()
        now_ns = self.get_clock().now().nanoseconds
        decision = self.loop.step_odometry(fix, now_ns * 1e-9, received=time.monotonic())
        if decision.command is not None:
            self._send(decision.command, fix, decision)
        published_ns, callback_s = time.time_ns(), time.perf_counter() - called
        # Everything below happens after the command is out. First the plan's collision
        # check, which changes what this step reports and the next steps' speed, not this
        # command (the loop's own order, as replay-check's receive_odometry makes it).
        decision = self.loop.check_step(decision)
        self._report_decision(decision)
        # The loop has just heard the sensor, so the next watchdog check is due a check period
        # from now: while odometry comes more often, the watchdog does not wake the executor.
        self._watchdog.reset()
        # Costmaps and transforms that came meanwhile, for the next step: taken here, after
        # the command, their reading is outside the odometry -> command latency.
        self._take_costmap_inputs()
        if idle_worker:  # nothing to swap in: the worker's liveness check can wait till now
            self._carry_out(self.path_updates.check_builder())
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
        self._report_decision(decision)

    def _report_decision(self, decision: Decision) -> None:
        """A sent decision to FollowPath, the log and (without a step) the diagnostics."""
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
        if not self._active:
            return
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
        self._take_costmap_inputs()  # also while no odometry comes: the queue stays short
        if time.monotonic() - self._diagnostics_sent_wall >= IDLE_PERIOD:
            self._publish_diagnostics()
        self._check_command_subscribers()

    def _check_command_subscribers(self) -> None:
        """WARN once for each subscriber of cmd_vel that takes another type than is sent.

        DDS matches no reader of another type and neither side says so (checked: a Twist
        publisher and a TwistStamped subscriber on Jazzy's Fast DDS both stay silent): the
        robot just does not move. Most likely a parameter file from before twist_stamped,
        whose ``twist`` meant TwistStamped; a WARN on every ``twist`` would nag the users who
        mean it, so the mismatch itself is what is reported, once it was seen on two checks
        in a row: a recorder following cmd_vel's type switches to it within 0.1 s.
        """
        if self.command_publisher is None:
            return
        name, sent = self.command_publisher.topic_name, self._velocity_type
        seen = self._mismatch_seen
        self._mismatch_seen = set()
        for info in self.get_subscriptions_info_by_topic(name):
            node = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
            key = (node, info.topic_type)
            if info.topic_type == sent or key in self._mismatched:
                continue
            self._mismatch_seen.add(key)
            if key not in seen:
                continue
            self._mismatched.add(key)
            hint = ("twist_stamped sends TwistStamped (what twist meant before)"
                    if sent == COMMAND_VELOCITY_UNSTAMPED.message_type
                    else "twist sends unstamped Twist")
            self.get_logger().warning(
                f"{name}: {node} subscribes {info.topic_type} but command_type "
                f"{self._command_type} sends {sent}: it gets no commands; command_type {hint}")

    def finish(self) -> None:
        """Final stop command if active, then release everything (the node is going).

        Reliable delivery does not need the acknowledgement, which Fast DDS reports only
        after its next heartbeat (about 1 s here): wait for it a quarter second at most.
        """
        if not self._configured:
            return
        wait_for = 0.0
        if self._active:
            self.get_logger().info(
                f"odometry receive -> command publish over {self.latency.summary()}")
            self._send(self.loop.final_stop(), None)
            self._active, wait_for = False, 0.25
        self._release(wait_for)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run mpc_tracker controller``."""
    return run_node(Controller, args, CONTROLLER_PROFILES)


if __name__ == "__main__":
    raise SystemExit(main())
