# SPDX-License-Identifier: Apache-2.0
"""Reversing through the nodes: a FollowPath goal with cusps, as Smac's planners send one.

Real controller and simulator processes over DDS (loopback, own ROS_DOMAIN_ID): a three-point
turn whose poses face the vehicle's heading (a reverse segment's against its travel) is
driven forward, backwards and forward again with ``allow_reversing``, and the goal succeeds
at its end; without it the path ends at its first cusp. ``mpc-tracker run --scenario
three_point_turn`` drives the road's three-point turn through the nodes and its recorded bag
evaluates without a false constraint violation.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from bag_helpers import REPO
from ros_processes import acquire_domain_id, ros_environment
from ros_rig import MESSAGES, Nav2Side, nav2_side, skip_without_nav2

skip_without_nav2()

from action_msgs.msg import GoalStatus  # noqa: E402

from mpc_tracker.analysis.evaluation import evaluate_run, load_run  # noqa: E402
from mpc_tracker.control.model import VehicleGeometry  # noqa: E402
from mpc_tracker.sim.manoeuvres import MANOEUVRES, manoeuvre_poses  # noqa: E402

POSES = manoeuvre_poses(MANOEUVRES["three_point_turn"], VehicleGeometry(), heading=0.0,
                        spacing=0.1)


@pytest.fixture
def rig(ros_domain, ros_processes, request) -> Any:
    start = {"initial_x": float(POSES[0, 0]), "initial_y": float(POSES[0, 1]),
             "initial_yaw": float(POSES[0, 2])}
    with nav2_side(ros_domain, ros_processes, request.param, start) as side:
        yield side, ros_processes


def final_position(side: Nav2Side) -> np.ndarray:
    pose = side.odometry[-1].pose.pose.position
    return np.array([pose.x, pose.y])


@pytest.mark.parametrize("rig", [{"allow_reversing": True}], indirect=True)
def test_a_three_point_turn_goal_is_driven_forward_backwards_forward_to_its_end(rig):
    side, processes = rig
    handle, feedback = side.send(MESSAGES.path(0, "map", POSES))
    response = side.result(handle, 120.0)
    log = processes.log("controller")
    assert response.status == GoalStatus.STATUS_SUCCEEDED, (response.result.error_msg, log)
    speeds = np.array([m.drive.speed for m in side.ackermann])
    assert speeds.min() < -0.5 and speeds.max() > 0.5, (speeds.min(), speeds.max())
    assert speeds.min() >= -1.0 - 1e-9  # reverse_speed_limit
    moving = np.sign(speeds[np.abs(speeds) > 0.05])
    runs = moving[np.r_[True, moving[1:] != moving[:-1]]]
    assert runs.tolist() == [1.0, -1.0, 1.0], runs  # forward, backwards, forward: two cusps
    assert "3 direction segments (FRF), 2 cusps" in log, log
    assert np.hypot(*(final_position(side) - POSES[-1, :2])) < 0.3
    assert feedback and feedback[0].feedback.distance_to_goal > 20.0  # across the segments


@pytest.mark.parametrize("rig", [{}], indirect=True)
def test_without_allow_reversing_the_goal_ends_at_the_first_cusp(rig):
    side, processes = rig
    handle, _ = side.send(MESSAGES.path(0, "map", POSES))
    response = side.result(handle, 60.0)
    assert response.status == GoalStatus.STATUS_ABORTED, processes.log("controller")
    assert "cusp" in response.result.error_msg
    assert min(m.drive.speed for m in side.ackermann) >= 0.0


def test_run_three_point_turn_records_a_bag_that_evaluates_truthfully(tmp_path):
    lease = acquire_domain_id()
    try:
        result = subprocess.run(
            [sys.executable, "-m", "mpc_tracker", "run", "--scenario", "three_point_turn",
             "--duration", "40", "--out", str(tmp_path / "out")],
            env={**os.environ, **ros_environment(lease.domain_id)}, cwd=REPO,
            capture_output=True, text=True, timeout=600)
    finally:
        lease.release()
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2/2 cusps stopped within cusp_tolerance (largest" in result.stdout, result.stdout
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    recorded = load_run(tmp_path / "out" / "bag")
    speeds = np.array(list(recorded.commands.values()))[:, 0]
    assert speeds.min() < -0.5 and speeds.max() > 0.5  # recorded reversing and forward
    assert recorded.parameters()["allow_reversing"] is True  # the bag says how it ran
    again = evaluate_run(recorded, recorded.parameters())
    for found in (metrics, again):
        assert found["constraint_violations"] == 0, found
        assert found["cusps"] == 2 and found["cusps_stopped"] == 1.0, found
        assert found["cusp_stop_error_max_m"] <= 0.1  # cusp_tolerance
        assert found["goal_reached"] and found["goal_position_error_m"] <= 0.25, found
        assert found["goal_heading_error_rad"] <= 0.25  # yaw_goal_tolerance
    assert metrics["cross_track_rms_m"] == pytest.approx(again["cross_track_rms_m"])
