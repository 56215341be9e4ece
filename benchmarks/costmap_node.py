# SPDX-License-Identifier: Apache-2.0
"""A local costmap for benchmarks/latency.py: 200 x 200 cells of 0.05 m around the robot, 2 Hz.

Stands in for Nav2's local costmap (costmap_2d's rolling window, its default size, resolution
and publish rate) on ``local_costmap/costmap`` with that topic's QoS, in the path's frame
``map``. Its obstacles are lethal cells fixed in the world, one cell in twenty, except within
``CLEARANCE`` of the reference path: the controller's check then has lethal cells in the
boxes around its footprints (the exact test runs) and never a collision, so it drives the same
run as without the check. The window follows the newest odometry (read raw, decoded only when a
grid is published) and starts once a path has come.
"""

from __future__ import annotations

import array
import time
from typing import Any

import numpy as np
from nav_msgs.msg import OccupancyGrid, Odometry, Path
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from scipy.spatial import cKDTree

from mpc_tracker.messages import path_arrays
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.topics import COSTMAP, ODOMETRY, REFERENCE_PATH

SIZE, RESOLUTION = 200, 0.05  # cells, m: Nav2's local costmap defaults (10 m x 10 m)
PERIOD = 0.5  # s: Nav2's local costmap publish_frequency 2 Hz
CLEARANCE = 4.5  # m kept free beside the path (study 3 starts 1.4 m off; footprint 2.4 m)
LETHAL = 100


def lethal_cells(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Whether world cell (i, j) holds an obstacle: one in twenty, fixed in the world."""
    mixed = (i.astype(np.int64) * 73856093) ^ (j.astype(np.int64) * 19349663)
    return (mixed % 20) == 0


class LocalCostmap(Node):
    """Odometry and the path in, a rolling OccupancyGrid out."""

    def __init__(self) -> None:
        super().__init__("costmap_node")
        self.publisher = self.create_publisher(OccupancyGrid, COSTMAP.name,
                                               qos_profile(COSTMAP.qos))
        self.create_subscription(Odometry, ODOMETRY.name, self._on_odometry,
                                 qos_profile(ODOMETRY.qos), raw=True)
        self.create_subscription(Path, REFERENCE_PATH.name, self._on_path,
                                 qos_profile(REFERENCE_PATH.qos))
        self._odometry: bytes | None = None
        self._path: cKDTree | None = None
        self.create_timer(PERIOD, self._publish)
        self.published = 0

    def _on_odometry(self, data: bytes, _info: Any = None) -> None:
        self._odometry = data

    def _on_path(self, msg: Path) -> None:
        poses, _ = path_arrays(msg)
        self._path = cKDTree(poses[:, :2])

    def _publish(self) -> None:
        if self._odometry is None or self._path is None:
            return
        odometry = deserialize_message(self._odometry, Odometry)
        position = odometry.pose.pose.position
        first_i = int(np.floor(position.x / RESOLUTION)) - SIZE // 2
        first_j = int(np.floor(position.y / RESOLUTION)) - SIZE // 2
        i, j = np.meshgrid(first_i + np.arange(SIZE), first_j + np.arange(SIZE))
        centres = np.column_stack([((i + 0.5) * RESOLUTION).ravel(),
                                   ((j + 0.5) * RESOLUTION).ravel()])
        distance, _ = self._path.query(centres, distance_upper_bound=CLEARANCE)
        data = np.where(lethal_cells(i, j).ravel() & np.isinf(distance), LETHAL, 0)
        grid = OccupancyGrid()
        grid.header.frame_id = odometry.header.frame_id or "map"
        grid.header.stamp.sec, grid.header.stamp.nanosec = divmod(time.time_ns(), 1_000_000_000)
        grid.info.resolution = RESOLUTION
        grid.info.width = grid.info.height = SIZE
        grid.info.origin.position.x = first_i * RESOLUTION
        grid.info.origin.position.y = first_j * RESOLUTION
        grid.info.origin.orientation.w = 1.0
        grid.data = array.array("b", data.astype(np.int8).tobytes())
        self.publisher.publish(grid)
        self.published += 1

    def finish(self) -> None:
        """Say how many grids went out."""
        self.get_logger().info(f"published {self.published} costmaps")


def main(args: list[str] | None = None) -> int:
    """Run until SIGINT/SIGTERM."""
    return run_node(LocalCostmap, args)


if __name__ == "__main__":
    raise SystemExit(main())
