# SPDX-License-Identifier: Apache-2.0
"""Nav2's FollowPath action (controller_server's interface), served from a process of its own.

A goal's path becomes the reference exactly as a path on ``reference_path`` does; what a
goal's progress means (feedback, succeeded, aborted and why) is decided by
:meth:`~mpc_tracker.control.control_loop.ControlLoop.goal_report`, so this is only the action
bookkeeping. Nav2 sends a new goal at each replan: a new goal ends the one before (aborted
with error code NONE and "preempted", as Nav2's simple action server does) and the loop
continues on the new path from the robot's progress and speed. A cancel stops the robot.

rclpy's action server decodes every goal in the process that serves it, before any callback
sees it: in the controller a 100,000-pose goal held the executor 4.5 s, and 0.77 s more to
serialize its path for the path worker, with no command meanwhile. On a second thread it
still held the interpreter up to 0.2 s at a time. So the server runs in a child process
(spawned; it dies with the controller, see :mod:`~mpc_tracker.nodes.child_process`) as the
node ``<controller>_follow_path`` in the controller's namespace, on the action name the
controller resolves (its remaps apply). The child sends each accepted goal's path serialized
through a pipe; the controller answers with the feedback and the outcome its loop decides.
A reader thread on each side takes the pipe's messages and wakes its executor with a guard
condition, so every rclpy object is used only on its executor's thread.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import queue
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from nav2_msgs.action import FollowPath  # here too: without it the controller has no server
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.serialization import serialize_message
from rclpy.task import Future

from mpc_tracker.control.control_loop import SUCCEEDED, GoalReport
from mpc_tracker.nodes.child_process import bind_to_parent
from mpc_tracker.nodes.fastdds_profiles import FOLLOW_PATH_PROFILES

CANCELED = "canceled"
INACTIVE = "the controller is inactive (lifecycle): activate it to take FollowPath goals"
REJECTION_LOG_PERIOD = 5.0  # s between two lines about goals rejected while inactive
PREEMPTED = "preempted"
SHUTDOWN = "controller shutting down"
CLOSE_TIMEOUT = 2.0  # s: how long the child may take to end its goal and exit
SERVER_SUFFIX = "_follow_path"  # the child's node name: the controller's and this
SERVER_NAME = "follow_path"  # the process's name (ps, /proc/PID/comm)


def _reader(connection: Any, inbox: queue.SimpleQueue, wake: Callable[[], None]) -> None:
    """A thread: each message of ``connection`` into ``inbox``, then ``wake``; None at its end."""
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):
            message = None
        inbox.put(message)
        try:
            wake()
        except Exception:  # noqa: BLE001 - the guard condition is gone: the node is going
            return
        if message is None:
            return


class _Mailbox:
    """Messages from pipes for one executor: reader threads queue them and wake it."""

    def __init__(self, node: Any, on_messages: Callable[[], None]) -> None:
        self._node = node
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._guard = node.create_guard_condition(on_messages)

    def listen(self, connection: Any) -> None:
        """Read ``connection`` on a thread of its own until it ends (then a None message)."""
        threading.Thread(target=_reader, args=(connection, self._queue, self._guard.trigger),
                         daemon=True).start()

    def messages(self) -> Iterator[tuple | None]:
        """The messages queued so far (on the executor, in ``on_messages``)."""
        while True:
            try:
                yield self._queue.get_nowait()
            except queue.Empty:
                return

    def close(self) -> None:
        self._node.destroy_guard_condition(self._guard)


# -- in the controller --------------------------------------------------------------------------
class FollowPathServer:
    """The controller's side: ``follow(data)`` tracks a serialized path, ``halt(reason)`` stops.

    ``active`` is whether a goal is followed; :meth:`report` sends the loop's feedback and
    outcome to the serving process. While not ``accepting`` (an inactive managed controller)
    the serving process rejects goals, as Nav2's servers do while inactive. The flag is shared
    memory, not a pipe message: a goal sent once the activate transition has answered must
    find it set, also in a serving process that has only just started.
    """

    def __init__(self, node: Any, name: str, follow: Callable[[bytes], None],
                 halt: Callable[[str], None], accepting: bool = True) -> None:
        self._node = node
        self._follow, self._halt = follow, halt
        self._action_name = node.resolve_topic_name(name)
        self._active: bytes | None = None  # the goal id followed
        # One byte both processes see (the spawn context's shared memory).
        self._accepting = multiprocessing.get_context("spawn").RawValue(ctypes.c_bool, accepting)
        self._closing = False
        self._mailbox = _Mailbox(node, self._take_messages)
        self._start()

    def _start(self) -> None:
        context = multiprocessing.get_context("spawn")
        self._connection, child = context.Pipe()
        node = self._node
        self._process = context.Process(
            target=serve, name="follow_path", daemon=True,
            args=(child, os.getpid(), self._action_name, node.get_name() + SERVER_SUFFIX,
                  node.get_namespace(), bool(node.get_parameter("use_sim_time").value),
                  self._accepting))
        self._process.start()
        self._ready = False  # until it says its action server is up
        child.close()
        self._mailbox.listen(self._connection)

    @property
    def active(self) -> bool:
        """Whether a goal is being followed."""
        return self._active is not None

    def _take_messages(self) -> None:
        """On the executor: the goals and cancels the serving process sent."""
        for message in self._mailbox.messages():
            if message is None:
                self._server_ended()
                return
            kind, goal_id = message[0], message[1]
            if kind == "ready":
                self._ready = True
            elif kind == "goal" and not self._accepting.value:  # came just before a deactivate
                self._send("finish", goal_id, "UNKNOWN", INACTIVE)
            elif kind == "goal":
                self._active = goal_id
                self._follow(message[2])
            elif kind == "cancel" and goal_id == self._active:
                self._active = None
                self._halt("FollowPath goal canceled")

    def _server_ended(self) -> None:
        """The serving process ended: expected at close, else it is started again.

        Not one that ended before its server was up: a new one would only end the same way.
        """
        if self._closing:
            return
        self._process.join(timeout=1.0)
        self._active = None
        self._connection.close()
        if not self._ready:
            self._closing = True
            self._node.get_logger().error(
                f"the FollowPath server process ended before its server was up (exit code "
                f"{self._process.exitcode}): no FollowPath server from now on")
            return
        self._node.get_logger().error(
            f"the FollowPath server process ended (exit code {self._process.exitcode}): "
            "starting a new one; its goal, if any, is lost")
        self._start()

    def _send(self, *message: Any) -> None:
        try:
            self._connection.send(message)
        except (OSError, ValueError):  # it died: its reader thread reports that
            pass

    def _finish(self, outcome: str, message: str) -> None:
        if self._active is not None:
            self._send("finish", self._active, outcome, message)
            self._active = None

    def set_accepting(self, accepting: bool) -> None:
        """Take new goals (an active controller) or reject them (an inactive one)."""
        self._accepting.value = accepting

    def abort(self, message: str) -> None:
        """End the goal followed, if any (the controller is deactivated)."""
        self._finish("UNKNOWN", message)

    def path_refused(self, message: str) -> None:
        """The goal's path was refused: abort the goal."""
        self._finish("INVALID_PATH", message)

    def replaced(self, message: str) -> None:
        """Another path source (the reference_path topic) took over: abort the goal."""
        self._finish("UNKNOWN", message)

    def report(self, report: GoalReport) -> None:
        """Feedback for the active goal; end it when the loop says it ended."""
        if self._active is None:
            return
        if report.distance_to_goal == report.distance_to_goal:  # none while it is unknown
            self._send("feedback", self._active, float(report.distance_to_goal),
                       _finite(report.speed))
        if report.outcome:
            self._finish(report.outcome, report.message)

    def close(self) -> None:
        """End the goal (the node is going) and the serving process."""
        self._closing = True
        self._finish("UNKNOWN", SHUTDOWN)
        self._send("close", None)
        self._process.join(timeout=CLOSE_TIMEOUT)
        if self._process.is_alive():
            self._process.kill()
            self._process.join(timeout=1.0)
        self._connection.close()
        self._mailbox.close()


def _finite(value: float) -> float:
    """A float32 field's value: NaN (unknown) as 0."""
    return float(value) if value == value else 0.0


# -- in the serving process ---------------------------------------------------------------------
@dataclass
class _Goal:
    handle: Any  # rclpy ServerGoalHandle
    done: Future = field(default_factory=Future)  # (outcome, message)

    def finish(self, outcome: str, message: str) -> None:
        if not self.done.done():
            self.done.set_result((outcome, message))


class _ActionHost:
    """The rclpy action server and its goals, on the serving process's executor."""

    def __init__(self, node: Any, action_name: str, connection: Any, accepting: Any) -> None:
        self._node, self._connection = node, connection
        self._goals: dict[bytes, _Goal] = {}
        self._active: _Goal | None = None
        self.closed = False
        self._accepting = accepting  # the controller's shared flag (a ctypes bool)
        self._mailbox = _Mailbox(node, self._take_messages)
        self._server = ActionServer(
            node, FollowPath, action_name, execute_callback=self._execute,
            goal_callback=self._on_goal_request, cancel_callback=self._cancel)
        self._mailbox.listen(connection)

    def _on_goal_request(self, _request: Any) -> GoalResponse:
        """Accept, unless the controller is inactive: then reject, saying why."""
        if self._accepting.value:
            return GoalResponse.ACCEPT
        # A BT retrying at its tick rate would fill the log: one line per REJECTION_LOG_PERIOD.
        self._node.get_logger().warning(f"FollowPath goal rejected: {INACTIVE}",
                                        throttle_duration_sec=REJECTION_LOG_PERIOD)
        return GoalResponse.REJECT

    async def _execute(self, handle: Any) -> Any:
        """Follow the goal's path until the controller ends it, or a cancel or a new goal."""
        goal_id = bytes(handle.goal_id.uuid)
        goal = _Goal(handle)
        previous, self._active = self._active, goal
        self._goals[goal_id] = goal
        if previous is not None:
            previous.finish(PREEMPTED, "preempted by a new goal")
        path = handle.request.path
        self._node.get_logger().info(
            f"FollowPath goal: {len(path.poses)} poses in frame '{path.header.frame_id}' "
            f"(controller_id '{handle.request.controller_id}')")
        if self.closed:
            goal.finish("UNKNOWN", SHUTDOWN)
        else:
            self._connection.send(("goal", goal_id, bytes(serialize_message(path))))
        outcome, message = await goal.done
        self._goals.pop(goal_id, None)
        if self._active is goal:
            self._active = None
        result = FollowPath.Result(error_code=FollowPath.Result.NONE, error_msg=message)
        if outcome == SUCCEEDED:
            handle.succeed()
        elif outcome == CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            if outcome not in (PREEMPTED, CANCELED):
                result.error_code = getattr(FollowPath.Result, outcome,
                                            FollowPath.Result.UNKNOWN)
            handle.abort()
        self._node.get_logger().info(f"FollowPath goal {outcome}: {message}")
        return result

    def _cancel(self, handle: Any) -> Any:
        """Accept; the active goal's cancel stops the robot and ends the goal."""
        goal = self._active
        if goal is not None and bytes(goal.handle.goal_id.uuid) == bytes(handle.goal_id.uuid):
            self._connection.send(("cancel", bytes(handle.goal_id.uuid)))
            goal.finish(CANCELED, "canceled: robot stopped")
        return CancelResponse.ACCEPT

    def _take_messages(self) -> None:
        """The controller's feedback, outcomes and close, on the executor."""
        for message in self._mailbox.messages():
            if message is None or message[0] == "close":
                self.closed = True
                for goal in list(self._goals.values()):
                    goal.finish("UNKNOWN", SHUTDOWN)
                continue
            kind, goal_id = message[0], message[1]
            goal = self._goals.get(goal_id)
            if goal is None:  # ended here already (preempted, canceled)
                continue
            if kind == "feedback":
                goal.handle.publish_feedback(FollowPath.Feedback(
                    distance_to_goal=message[2], speed=message[3]))
            elif kind == "finish":
                goal.finish(message[2], message[3])

    @property
    def idle(self) -> bool:
        """No goal is left to answer."""
        return not self._goals


def serve(connection: Any, parent_pid: int, action_name: str, node_name: str, namespace: str,
          use_sim_time: bool, accepting: Any) -> None:
    """The serving process: the action server until the controller closes it or goes."""
    bind_to_parent(parent_pid, SERVER_NAME)  # niced too
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions

    with FOLLOW_PATH_PROFILES.applied() as patient:
        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        node = rclpy.create_node(node_name, namespace=namespace, parameter_overrides=[
            Parameter("use_sim_time", Parameter.Type.BOOL, use_sim_time)])
        host = _ActionHost(node, action_name, connection, accepting)
    waits = (f"responses wait up to {FOLLOW_PATH_PROFILES.response_match_limit:g} s for a new "
             "client" if patient else "responses as the user's Fast DDS profiles say")
    node.get_logger().info(
        f"FollowPath server on {action_name} (process {os.getpid()}; {waits})")
    connection.send(("ready", None))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not host.closed:
            executor.spin_once(timeout_sec=1.0)
        for _ in range(20):  # the goals' results go out before the server does
            if host.idle:
                break
            executor.spin_once(timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
