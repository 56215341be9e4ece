# SPDX-License-Identifier: Apache-2.0
"""Nav2's goal and progress checks through the nodes (issue 21), over DDS.

Real controller and simulator processes (loopback, own ROS_DOMAIN_ID), a FollowPath client as
Nav2's bt_navigator is one: a path whose last orientation the car cannot reach ends ABORTED
with NO_VALID_CONTROL and the heading in its message, the robot stopped at the end; a robot
commanded but held back (the simulator's ``plant_speed_scale`` 0.1: a dragging brake) that
cannot move ``required_movement_radius`` within ``movement_time_allowance`` ends ABORTED with
FAILED_TO_MAKE_PROGRESS, stopped. Feedback keeps ``distance_to_goal`` and ``speed``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from ros_rig import MESSAGES, nav2_side, skip_without_nav2

skip_without_nav2()

from action_msgs.msg import GoalStatus  # noqa: E402
from nav2_msgs.action import FollowPath  # noqa: E402

HEADING = 0.2  # rad: poses with orientations (all-identity ones mean none)


def diagonal(length: float, last_yaw: float) -> Any:
    s = np.arange(0.0, length + 1e-9, 0.5)
    poses = np.column_stack([s * math.cos(HEADING), s * math.sin(HEADING),
                             np.full_like(s, HEADING)])
    poses[-1, 2] = last_yaw
    return MESSAGES.path(0, "map", poses)


@pytest.fixture
def rig(ros_domain, ros_processes, request) -> Any:
    controller, simulator = getattr(request, "param", ({}, {}))
    with nav2_side(ros_domain, ros_processes, controller,
                   {"initial_yaw": HEADING, **simulator}) as side:
        yield side, ros_processes


def test_a_goal_heading_the_car_cannot_reach_aborts_once_stopped_at_the_end(rig):
    side, processes = rig
    handle, feedback = side.send(diagonal(8.0, last_yaw=HEADING + 0.6))
    response = side.result(handle, 60.0)
    log = processes.log("controller")
    assert response.status == GoalStatus.STATUS_ABORTED, log
    assert response.result.error_code == FollowPath.Result.NO_VALID_CONTROL, log
    assert "heading -0.6 rad off" in response.result.error_msg
    assert "yaw_goal_tolerance 0.25 rad" in response.result.error_msg
    pose = side.odometry[-1].pose.pose.position
    assert math.hypot(pose.x - 8.0 * math.cos(HEADING),
                      pose.y - 8.0 * math.sin(HEADING)) < 0.25  # at the end, as it should be
    assert side.speed() < 0.05
    assert feedback and max(f.feedback.speed for f in feedback) > 0.5
    assert feedback[0].feedback.distance_to_goal > 6.0


@pytest.mark.parametrize("rig", [({"movement_time_allowance": 2.0},
                                  {"plant_speed_scale": 0.1})], indirect=True)
def test_a_robot_held_back_aborts_with_failed_to_make_progress(rig):
    side, processes = rig
    handle, feedback = side.send(diagonal(30.0, last_yaw=HEADING))
    response = side.result(handle, 60.0)
    log = processes.log("controller")
    assert response.status == GoalStatus.STATUS_ABORTED, log
    assert response.result.error_code == FollowPath.Result.FAILED_TO_MAKE_PROGRESS, log
    assert "(required_movement_radius)" in response.result.error_msg
    # The halt's own line repeats at most every 2 s (LOG_REPEAT): it may come after the result.
    side.probe.wait_for(lambda: "stopped: no progress within movement_time_allowance"
                        in processes.log("controller"), 10.0, "the halt's line")
    side.probe.wait_for(lambda: side.speed() < 1e-3, 5.0, "the robot stopped")
    log = processes.log("controller")
    assert log.count("[controller]: no progress: the robot moved less than 0.5 m") == 1, log
    assert feedback and all(f.feedback.distance_to_goal > 28.0 for f in feedback)
