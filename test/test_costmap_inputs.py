# SPDX-License-Identifier: Apache-2.0
"""The costmap inputs' readers, in this process over loopback DDS: no executor, taken in order.

CostmapInputs takes messages as rclpy's executor does (``Subscription.handle.take_message``,
which rclpy does not promise): this fails if an rclpy upgrade changes that, and shows that
what waits is taken in the order it arrived, a transform message's links each once.
"""

from __future__ import annotations

import math

import pytest
from ros_processes import RosProbe

from mpc_tracker.nodes.costmap_inputs import (
    COSTMAP_FIELDS,
    TRANSFORM_FIELDS,
    UPDATE_FIELDS,
    CostmapInputs,
)
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import COSTMAP, COSTMAP_UPDATES, TF

pytest.importorskip("tf2_msgs.msg")
pytest.importorskip("map_msgs.msg")
from geometry_msgs.msg import TransformStamped  # noqa: E402
from map_msgs.msg import OccupancyGridUpdate  # noqa: E402
from nav_msgs.msg import OccupancyGrid  # noqa: E402
from tf2_msgs.msg import TFMessage  # noqa: E402


def link(parent: str, child: str, x: float) -> TransformStamped:
    transform = TransformStamped()
    transform.header.frame_id, transform.child_frame_id = parent, child
    transform.transform.translation.x = x
    transform.transform.rotation.w = 1.0
    return transform


def test_waiting_costmaps_updates_and_transforms_are_taken_once_in_arrival_order(ros_domain):
    probe = RosProbe(ros_domain, "costmap_side")
    try:
        inputs = CostmapInputs(probe.node, OccupancyGrid, OccupancyGridUpdate, TFMessage)
        assert inputs.topics == ["/local_costmap/costmap", "/local_costmap/costmap_updates",
                                 "/tf", "/tf_static"]
        grids = probe.node.create_publisher(OccupancyGrid, COSTMAP.name,
                                            qos_profile(COSTMAP.qos))
        updates = probe.node.create_publisher(OccupancyGridUpdate, COSTMAP_UPDATES.name,
                                              qos_profile(COSTMAP_UPDATES.qos))
        transforms = probe.node.create_publisher(TFMessage, TF.name, qos_profile(TF.qos))
        for publisher in (grids, updates, transforms):
            probe.wait_for(lambda p=publisher: p.get_subscription_count() >= 1, 20.0,
                           f"the reader of {publisher.topic_name}")
        grid = OccupancyGrid()
        grid.header.frame_id = "odom"
        grid.info.resolution, grid.info.width, grid.info.height = 0.5, 2, 2
        grid.info.origin.orientation.w = 1.0
        grid.data = [0, 0, 0, 100]
        update = OccupancyGridUpdate()
        update.header.frame_id, update.width, update.height, update.data = "odom", 1, 1, [100]
        transforms.publish(TFMessage(transforms=[link("map", "odom", 1.0),
                                                 link("odom", "base_link", 2.0)]))
        grids.publish(grid)
        updates.publish(update)
        transforms.publish(TFMessage(transforms=[link("map", "odom", 3.0)]))
        taken: list = []
        probe.wait_for(lambda: bool(taken.extend(inputs.take())) or len(taken) >= 5, 20.0,
                       "the five inputs")
        assert [kind for kind, _ in taken] == [TRANSFORM_FIELDS, TRANSFORM_FIELDS,
                                               COSTMAP_FIELDS, UPDATE_FIELDS, TRANSFORM_FIELDS]
        assert [(f["child"], f["x"]) for kind, f in taken if kind == TRANSFORM_FIELDS] == [
            ("odom", 1.0), ("base_link", 2.0), ("odom", 3.0)]
        assert taken[2][1]["width"] == 2 and math.isclose(taken[2][1]["resolution"], 0.5)
        assert inputs.take() == []  # each taken once
        inputs.close()
    finally:
        probe.close()
