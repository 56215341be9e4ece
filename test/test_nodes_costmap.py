# SPDX-License-Identifier: Apache-2.0
"""The collision check over DDS: real controller and simulator processes, a costmap with a blob.

The test process is the Nav2 side: it publishes a ``nav_msgs/OccupancyGrid`` on
``local_costmap/costmap`` as Nav2's costmap_2d publisher does (reliable, transient_local, depth
1; frame ``map``) with a lethal 1 m x 1 m blob on the path 20 m ahead, and sends a FollowPath
goal along the line through it. The robot (antenna 1.25 m ahead of the rear axle, the default
footprint's front 3.4 m ahead of it) cruises at 2 m/s, brakes, stands still with its front
short of the blob, and the goal aborts with NO_VALID_CONTROL once the path stayed blocked for
``collision_timeout``.
"""

from __future__ import annotations

import math

import numpy as np
from ros_processes import RosProbe, ros_environment
from ros_rig import Nav2Side, skip_without_nav2, start_realtime, straight_path

skip_without_nav2()

from nav2_msgs.action import FollowPath  # noqa: E402
from nav_msgs.msg import OccupancyGrid  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

BLOB_X = 20.0  # m, centre of the blob on the path (y = 0)
RESOLUTION = 0.1  # m
SIZE = 400  # cells, from (-5, -20) m
FRONT = 2.5 + 0.9  # m, rear axle to the default footprint's front
OFFSET = 1.25  # m, antenna ahead of the rear axle (odometry is the antenna's)
TIMEOUT = 4.0  # s, collision_timeout


def costmap() -> tuple[OccupancyGrid, float]:
    """A grid with the blob, stamped now-ish (no age check here); the blob's near edge (m)."""
    centres = (np.arange(SIZE) + 0.5) * RESOLUTION
    x, y = np.meshgrid(-5.0 + centres, -20.0 + centres)
    blob = (np.abs(x - BLOB_X) <= 0.5) & (np.abs(y) <= 0.5)
    data = np.zeros((SIZE, SIZE), dtype=np.int8)
    data[blob] = 100
    grid = OccupancyGrid()
    grid.header.frame_id = "map"
    grid.info.resolution = RESOLUTION
    grid.info.width = grid.info.height = SIZE
    grid.info.origin.position.x, grid.info.origin.position.y = -5.0, -20.0
    grid.info.origin.orientation.w = 1.0
    grid.data = data.ravel().tolist()
    return grid, float(x[blob].min() - 0.5 * RESOLUTION)


def test_the_robot_stops_before_a_blob_on_the_path_and_the_goal_aborts(
        ros_domain, ros_processes):
    # The default rectangle given as -p footprint:=[...] (a list parameter declared empty).
    start_realtime(ros_processes, ros_environment(ros_domain), controller={
        "use_costmap": True, "costmap_timeout": 0.0, "collision_timeout": TIMEOUT,
        "footprint": [FRONT, 0.9, -0.9, 0.9, -0.9, -0.9, FRONT, -0.9]})
    probe = RosProbe(ros_domain, "nav2_side")
    try:
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        publisher = probe.node.create_publisher(OccupancyGrid, "local_costmap/costmap", qos)
        probe.wait_for(lambda: publisher.get_subscription_count() >= 1, 20.0,
                       "the controller's costmap subscription")
        [info] = probe.node.get_subscriptions_info_by_topic("/local_costmap/costmap")
        assert info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        grid, edge = costmap()
        publisher.publish(grid)
        side = Nav2Side(probe)
        handle, _ = side.send(straight_path(40.0))
        probe.wait_for(lambda: side.speed() > 1.9, 30.0, "the cruise speed")
        response = side.result(handle, 60.0)
        log = ros_processes.log("controller")
        assert response.status == 6, log  # GoalStatus.STATUS_ABORTED
        assert response.result.error_code == FollowPath.Result.NO_VALID_CONTROL
        assert f"collision_timeout {TIMEOUT:g} s" in response.result.error_msg
        last = side.odometry[-1]
        front = last.pose.pose.position.x - OFFSET + FRONT
        margin = edge - front
        print(f"stopped {margin:.3f} m before the blob (front {front:.3f} m, edge {edge:.3f} m)")
        assert 0.0 < margin < 1.5, log
        assert math.hypot(last.twist.twist.linear.x, last.twist.twist.linear.y) < 0.01
        warnings = [line for line in log.splitlines() if "obstacle on the plan" in line]
        assert warnings and "WARN" in warnings[0], log
        assert "Traceback" not in log
    finally:
        probe.close()
