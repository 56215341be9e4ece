# SPDX-License-Identifier: Apache-2.0
"""Nav2's FollowPath action (controller_server's interface) on the controller node.

A goal's path becomes the reference exactly as a path on ``reference_path`` does; what a
goal's progress means (feedback, succeeded, aborted and why) is decided by
:meth:`~mpc_tracker.control.loop.ControlLoop.goal_report`, so this is only the action
bookkeeping. Nav2 sends a new goal at each replan: a new goal ends the one before (aborted
with error code NONE and "preempted", as Nav2's simple action server does) and the loop
continues on the new path from the robot's progress and speed. A cancel stops the robot.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from nav2_msgs.action import FollowPath
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.task import Future

from mpc_tracker.control.loop import SUCCEEDED, GoalReport

CANCELED = "canceled"
PREEMPTED = "preempted"


@dataclass
class _Goal:
    handle: Any  # rclpy ServerGoalHandle
    done: Future = field(default_factory=Future)  # (outcome, message)

    def finish(self, outcome: str, message: str) -> None:
        if not self.done.done():
            self.done.set_result((outcome, message))


class FollowPathServer:
    """The action server; ``follow(path)`` tracks a path, ``halt(reason)`` stops the robot."""

    def __init__(self, node: Node, name: str, follow: Callable[[Any], None],
                 halt: Callable[[str], None]) -> None:
        self._follow = follow
        self._halt = halt
        self._active: _Goal | None = None
        self._logger = node.get_logger()
        self._server = ActionServer(
            node, FollowPath, name, execute_callback=self._execute,
            goal_callback=lambda _request: GoalResponse.ACCEPT,
            cancel_callback=self._cancel)

    @property
    def active(self) -> bool:
        """Whether a goal is being followed."""
        return self._active is not None

    async def _execute(self, handle: Any) -> Any:
        """Follow the goal's path until the loop says it ended, it is cancelled or preempted."""
        goal = _Goal(handle)
        previous, self._active = self._active, goal
        if previous is not None:
            previous.finish(PREEMPTED, "preempted by a new goal")
        path = handle.request.path
        self._logger.info(f"FollowPath goal: {len(path.poses)} poses in frame "
                          f"'{path.header.frame_id}' (controller_id "
                          f"'{handle.request.controller_id}')")
        self._follow(path)
        outcome, message = await goal.done
        if self._active is goal:
            self._active = None
        result = FollowPath.Result(error_code=FollowPath.Result.NONE, error_msg=message)
        if outcome == SUCCEEDED:
            handle.succeed()
        elif outcome == CANCELED and handle.is_cancel_requested:
            handle.canceled()
        else:
            if outcome not in (PREEMPTED, CANCELED):
                result.error_code = getattr(FollowPath.Result, outcome, FollowPath.Result.UNKNOWN)
            handle.abort()
        self._logger.info(f"FollowPath goal {outcome}: {message}")
        return result

    def _cancel(self, handle: Any) -> CancelResponse:
        """Accept, stop the robot and end the goal."""
        goal = self._active
        if goal is not None and goal.handle.goal_id.uuid.tobytes() == \
                handle.goal_id.uuid.tobytes():
            self._halt("FollowPath goal canceled")
            goal.finish(CANCELED, "canceled: robot stopped")
        return CancelResponse.ACCEPT

    def path_refused(self, message: str) -> None:
        """The goal's path was refused: abort the goal."""
        if self._active is not None:
            self._active.finish("INVALID_PATH", message)

    def replaced(self, message: str) -> None:
        """Another path source (the reference_path topic) took over: abort the goal."""
        if self._active is not None:
            self._active.finish("UNKNOWN", message)

    def report(self, report: GoalReport) -> None:
        """Feedback for the active goal; end it when the loop says it ended."""
        goal = self._active
        if goal is None:
            return
        if report.distance_to_goal == report.distance_to_goal:  # none while it is unknown
            goal.handle.publish_feedback(FollowPath.Feedback(
                distance_to_goal=float(report.distance_to_goal), speed=_finite(report.speed)))
        if report.outcome:
            goal.finish(report.outcome, report.message)

    def close(self) -> None:
        """End the goal (the node is going) and destroy the server."""
        if self._active is not None:
            self._active.finish("UNKNOWN", "controller shutting down")
        self._server.destroy()


def _finite(value: float) -> float:
    """A float32 field's value: NaN (unknown) as 0."""
    return float(value) if value == value else 0.0
