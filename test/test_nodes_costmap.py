# SPDX-License-Identifier: Apache-2.0
"""The collision check over DDS: real controller and simulator processes, a costmap with a blob.

The test process is the Nav2 side: it publishes a ``nav_msgs/OccupancyGrid`` on
``local_costmap/costmap`` as Nav2's costmap_2d publisher does (reliable, transient_local, depth
1; frame ``map``) with a lethal 1 m x 1 m blob on the path 20 m ahead, and sends a FollowPath
goal along the line through it. The robot (antenna 1.25 m ahead of the rear axle, the default
footprint's front 3.4 m ahead of it) cruises at 2 m/s, brakes, stands still with its front
short of the blob, and the goal aborts with NO_VALID_CONTROL once the path stayed blocked for
``collision_timeout``. Drawn in ``odom`` instead (Nav2's local costmap frame), with
``map -> odom`` latched on /tf_static as a static_transform_publisher sends it, the blob lies
at the same map point and the robot stops as before it. Sent as Nav2 sends a change between
whole grids (a blob-free grid, then the blob's cells as a map_msgs/OccupancyGridUpdate on
``local_costmap/costmap_updates``), it stops the robot too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ros_processes import RosProbe, ros_environment
from ros_rig import Nav2Side, skip_without_nav2, start_realtime, straight_path

skip_without_nav2()

from geometry_msgs.msg import TransformStamped  # noqa: E402
from nav2_msgs.action import FollowPath  # noqa: E402
from nav_msgs.msg import OccupancyGrid  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402

TFMessage = pytest.importorskip("tf2_msgs.msg").TFMessage
OccupancyGridUpdate = pytest.importorskip("map_msgs.msg").OccupancyGridUpdate

BLOB_X = 20.0  # m, centre of the blob on the path (y = 0)
RESOLUTION = 0.1  # m
SIZE = 400  # cells, from (-5, -20) m
FRONT = 2.5 + 0.9  # m, rear axle to the default footprint's front
OFFSET = 1.25  # m, antenna ahead of the rear axle (odometry is the antenna's)
TIMEOUT = 4.0  # s, collision_timeout
ODOM_IN_MAP = (5.0, 2.0, 0.3)  # odom's pose in map (m, m, rad): map -> odom on /tf_static


def costmap(frame: str) -> tuple[OccupancyGrid, float]:
    """A grid in ``frame`` with the blob at map (BLOB_X, 0), stamped 0 (no age check here),
    and the blob's near edge (m, map x)."""
    centres = (np.arange(SIZE) + 0.5) * RESOLUTION
    x, y = np.meshgrid(-5.0 + centres, -20.0 + centres)
    centre_x, centre_y, turn = BLOB_X, 0.0, 0.0
    if frame == "odom":
        x0, y0, turn = ODOM_IN_MAP
        dx, dy = BLOB_X - x0, -y0
        centre_x = math.cos(turn) * dx + math.sin(turn) * dy
        centre_y = -math.sin(turn) * dx + math.cos(turn) * dy
    blob = (np.abs(x - centre_x) <= 0.5) & (np.abs(y - centre_y) <= 0.5)
    data = np.zeros((SIZE, SIZE), dtype=np.int8)
    data[blob] = 100
    grid = OccupancyGrid()
    grid.header.frame_id = frame
    grid.info.resolution = RESOLUTION
    grid.info.width = grid.info.height = SIZE
    grid.info.origin.position.x, grid.info.origin.position.y = -5.0, -20.0
    grid.info.origin.orientation.w = 1.0
    grid.data = data.ravel().tolist()
    # The square's near side (map): its nearest corner when it is turned.
    return grid, BLOB_X - 0.5 * (math.cos(turn) + math.sin(turn))


def split_off_the_blob(grid: OccupancyGrid) -> OccupancyGridUpdate:
    """Empty ``grid``'s lethal cells and return them as the update that puts them back:
    the smallest window around them, as Nav2's publisher bounds a change."""
    data = np.array(grid.data, dtype=np.int8).reshape(SIZE, SIZE)
    rows, columns = np.nonzero(data == 100)
    y0, y1, x0, x1 = rows.min(), rows.max() + 1, columns.min(), columns.max() + 1
    update = OccupancyGridUpdate()
    update.header.frame_id = grid.header.frame_id
    update.x, update.y, update.width, update.height = int(x0), int(y0), int(x1 - x0), int(y1 - y0)
    update.data = data[y0:y1, x0:x1].ravel().tolist()
    data[data == 100] = 0
    grid.data = data.ravel().tolist()
    return update


def map_to_odom() -> TFMessage:
    """map -> odom (ODOM_IN_MAP) as tf2_ros's static_transform_publisher latches it."""
    message = TFMessage()
    link = TransformStamped()
    link.header.frame_id, link.child_frame_id = "map", "odom"
    x, y, yaw = ODOM_IN_MAP
    link.transform.translation.x, link.transform.translation.y = x, y
    link.transform.rotation.z, link.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    message.transforms = [link]
    return message


# Remapped: the costmap and /tf_static where a namespaced stack sends them (the controller
# reads them in a node of its own, which must take the controller's remaps).
REMAPS = {"local_costmap/costmap": "/nav/costmap", "/tf_static": "/nav/tf_static"}


@pytest.mark.parametrize("frame, sent, remaps", [("map", "whole", {}), ("odom", "whole", {}),
                                                 ("map", "update", {}),
                                                 ("odom", "whole", REMAPS)])
def test_the_robot_stops_before_a_blob_on_the_path_and_the_goal_aborts(
        frame, sent, remaps, ros_domain, ros_processes):
    # The default rectangle given as -p footprint:=[...] (a list parameter declared empty).
    start_realtime(ros_processes, ros_environment(ros_domain), controller={
        "use_costmap": True, "costmap_timeout": 0.0, "collision_timeout": TIMEOUT,
        "footprint": [FRONT, 0.9, -0.9, 0.9, -0.9, -0.9, FRONT, -0.9]},
        controller_remaps=remaps)
    probe = RosProbe(ros_domain, "nav2_side")
    try:
        qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
        costmap_topic = remaps.get("local_costmap/costmap", "/local_costmap/costmap")
        publisher = probe.node.create_publisher(OccupancyGrid, costmap_topic, qos)
        probe.wait_for(lambda: publisher.get_subscription_count() >= 1, 20.0,
                       "the controller's costmap subscription")
        [info] = probe.node.get_subscriptions_info_by_topic(costmap_topic)
        assert info.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        if frame == "odom":  # latched, as tf2_ros's static broadcaster (depth 1)
            static = probe.node.create_publisher(TFMessage,
                                                 remaps.get("/tf_static", "/tf_static"), qos)
            probe.wait_for(lambda: static.get_subscription_count() >= 1, 20.0,
                           "the controller's /tf_static subscription")
            static.publish(map_to_odom())
        grid, edge = costmap(frame)
        update = split_off_the_blob(grid) if sent == "update" else None
        publisher.publish(grid)
        if update is not None:  # as Nav2's publisher: reliable, transient_local, depth 1
            updates = probe.node.create_publisher(OccupancyGridUpdate,
                                                  "local_costmap/costmap_updates", qos)
            probe.wait_for(lambda: updates.get_subscription_count() >= 1, 20.0,
                           "the controller's costmap update subscription")
            # The update must follow the grid it changes: both reliable, from one writer
            # each, so wait until the controller logged taking the grid.
            probe.wait_for(lambda: "costmap 400 x 400" in ros_processes.log("controller"),
                           20.0, "the controller taking the blob-free grid")
            updates.publish(update)
        side = Nav2Side(probe, ros_processes)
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
