# SPDX-License-Identifier: Apache-2.0
"""Nav2's controller contract on a car: has the robot reached the goal, is it making progress?

Nav2's controller_server asks two plugins each cycle: a goal checker (SimpleGoalChecker: the
robot within ``xy_goal_tolerance`` of the path's last pose and its yaw within
``yaw_goal_tolerance``; ``stateful``: once the position was within tolerance only the yaw is
judged, until a new path) and a progress checker (SimpleProgressChecker: the robot must move
``required_movement_radius`` from a baseline pose within ``movement_time_allowance``, the
baseline moving to wherever it got that far). These are the same two rules, with Nav2's names
and defaults, on the antenna odometry and its stamps, for the control loop to apply.

Two things differ because the robot is a car. The goal is judged only where the path's own
stop condition holds (within ``goal_tolerance`` of its end along the path, the tracker then
holding the robot): a car cannot turn in place to fix its heading, so a robot stopped there
outside the tolerances stays outside them and is reported, not retried. And the progress
check pauses (its baseline follows the robot) while the car is held on purpose: at rest
steering for the next segment at a cusp, stopped before an obstacle (whose own
``collision_timeout`` ends a goal), at the end of the path, or on a reference slower than
``required_movement_radius / movement_time_allowance`` (waiting for a timed trajectory's
start, a tiny speed limit), which could not make the progress asked.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mpc_tracker.control.arrays import FloatArray
from mpc_tracker.control.model import wrap_angle
from mpc_tracker.control.path_waypoints import pose_headings
from mpc_tracker.params import with_defaults

__all__ = ["GoalChecker", "GoalVerdict", "ProgressChecker"]


@dataclass(frozen=True)
class GoalVerdict:
    """The goal check of one pose: reached, and by how much it is off where it is not."""

    reached: bool
    position_error: float  # m, antenna to the path's last pose
    heading_error: float  # rad, vehicle's heading minus the goal's; NaN: the goal has none
    position_latched: bool  # stateful: the position was within tolerance once

    def describe(self, checker: GoalChecker) -> str:
        """Why the goal is not reached, for a person ("" when it is)."""
        problems = []
        if not self.position_latched:
            problems.append(f"{self.position_error:.3g} m from the goal "
                            f"(xy_goal_tolerance {checker.xy_tolerance:g} m)")
        if math.isfinite(self.heading_error) and abs(self.heading_error) > checker.yaw_tolerance:
            problems.append(f"heading {self.heading_error:+.3g} rad off the goal's "
                            f"(yaw_goal_tolerance {checker.yaw_tolerance:g} rad)")
        return ", ".join(problems)


class GoalChecker:
    """Nav2's SimpleGoalChecker for the goal pose ``goal`` (3,) [x (m), y (m), yaw (rad)].

    ``goal``'s yaw is NaN when the path gives none (then only the position is judged). The
    heading judged is the vehicle's, the odometry's yaw, also at the end of a reverse segment
    (where the vehicle faces against its travel, as the planner's poses do).
    """

    def __init__(self, goal: FloatArray, xy_tolerance: float, yaw_tolerance: float,
                 stateful: bool) -> None:
        self.goal = np.asarray(goal, dtype=float)
        self.xy_tolerance = float(xy_tolerance)
        self.yaw_tolerance = float(yaw_tolerance)
        self.stateful = bool(stateful)
        self.position_latched = False

    @classmethod
    def for_path(cls, poses: FloatArray, values: Mapping[str, Any]) -> GoalChecker:
        """The checker of a path of poses ``(K, 3)`` (yaw NaN where unknown), K >= 1.

        The goal's heading is the last pose's orientation where the path has orientations:
        a grid planner's identity poses (:func:`pose_headings`) carry a goal orientation the
        path's geometry does not end with, which a car cannot turn in place to.
        """
        values = with_defaults(values)
        poses = np.asarray(poses, dtype=float)
        goal = np.array([poses[-1, 0], poses[-1, 1], pose_headings(poses[:, 2])[-1]])
        return cls(goal, values["xy_goal_tolerance"], values["yaw_goal_tolerance"],
                   values["goal_check_stateful"])

    def check(self, state: FloatArray) -> GoalVerdict:
        """The verdict for the antenna ``state`` (3,) [x (m), y (m), vehicle heading (rad)]."""
        position_error = float(np.hypot(*(np.asarray(state[:2], dtype=float) - self.goal[:2])))
        within = position_error <= self.xy_tolerance
        if within and self.stateful:
            self.position_latched = True
        latched = within or self.position_latched
        heading_error = math.nan
        if math.isfinite(self.goal[2]):
            heading_error = float(wrap_angle(float(state[2]) - self.goal[2]))
        heading_ok = not math.isfinite(heading_error) or abs(heading_error) <= self.yaw_tolerance
        return GoalVerdict(latched and heading_ok, position_error, heading_error, latched)


class ProgressChecker:
    """Nav2's SimpleProgressChecker on antenna positions and odometry stamps.

    :meth:`check` answers how long (s) the robot has been without progress once that exceeds
    ``allowance``; :meth:`pause` moves the baseline to the robot (the car is held on purpose);
    :meth:`reset` forgets it (the next check starts one).
    """

    def __init__(self, radius: float, allowance: float) -> None:
        self.radius = float(radius)  # m
        self.allowance = float(allowance)  # s
        self.baseline: tuple[float, float, float] | None = None  # x (m), y (m), time (s)

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> ProgressChecker:
        """With ``required_movement_radius`` and ``movement_time_allowance``."""
        values = with_defaults(values)
        return cls(values["required_movement_radius"], values["movement_time_allowance"])

    @property
    def slowest_progress(self) -> float:
        """Speed (m/s) below which a reference cannot make the progress asked: radius / time."""
        return self.radius / self.allowance

    def reset(self) -> None:
        """No baseline: the next check starts from where the robot is then."""
        self.baseline = None

    def pause(self, position: FloatArray, time: float) -> None:
        """The car is held on purpose at ``position`` (2,) m, ``time`` s: start again here."""
        self.baseline = (float(position[0]), float(position[1]), float(time))

    def check(self, position: FloatArray, time: float) -> float | None:
        """Seconds without progress when more than ``allowance``, else None (progressing)."""
        baseline = self.baseline
        if baseline is None or math.hypot(position[0] - baseline[0],
                                          position[1] - baseline[1]) > self.radius:
            self.pause(position, time)
            return None
        waited = time - baseline[2]
        return waited if waited > self.allowance else None
