# SPDX-License-Identifier: Apache-2.0
"""A node that answers every odometry at once with a stop command carrying the odometry's stamp.

The floor of benchmarks/latency.py: the same rclpy executor loop as the package's nodes
(:func:`mpc_tracker.nodes.runner.run_node`), the same topics and QoS, the same DDS, the
odometry taken raw and decoded with rclpy's ``deserialize_message``, a reply built by
:mod:`mpc_tracker.messages`, and no work in between. It reports its receive -> publish time
as the controller does (``receive_to_publish_ms`` in /diagnostics, at most every 0.1 s, and
every step's at exit), so the controller's latency above this floor is its own.
"""

from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from mpc_tracker.analysis.latency_histogram import LatencyHistogram
from mpc_tracker.messages import Status, stamp_nanoseconds
from mpc_tracker.nodes.qos import ROS_MESSAGES, qos_profile
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.topics import COMMAND_VELOCITY, DIAGNOSTICS, ODOMETRY

DIAGNOSTICS_PERIOD_NS = 100_000_000
STOP = np.zeros(2)


class Echo(Node):
    """Odometry in, a zero TwistStamped with the same stamp out."""

    def __init__(self) -> None:
        super().__init__("echo")
        self.publisher = self.create_publisher(
            TwistStamped, COMMAND_VELOCITY.name, qos_profile(COMMAND_VELOCITY.qos)
        )
        self.diagnostics = self.create_publisher(
            DiagnosticArray, DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos)
        )
        self.create_subscription(Odometry, ODOMETRY.name, self._on_odometry,
                                 qos_profile(ODOMETRY.qos), raw=True)
        self._reported_ns = 0
        self.latency = LatencyHistogram()

    def _on_odometry(self, data: bytes, info: dict[str, int]) -> None:
        try:
            msg = deserialize_message(data, Odometry)
        except Exception as error:  # rclpy raises its own errors for malformed bytes
            self.get_logger().error(f"odometry could not be read: {error}")
            return
        self.publisher.publish(ROS_MESSAGES.command(stamp_nanoseconds(msg.header.stamp),
                                                    msg.child_frame_id, STOP, 1.0))
        published_ns = time.time_ns()
        latency_ms = 1e-6 * (published_ns - info["received_timestamp"])
        self.latency.add(latency_ms)
        if published_ns - self._reported_ns >= DIAGNOSTICS_PERIOD_NS:
            self._reported_ns = published_ns
            status = Status("ok", "echo", "echo", "mpc_tracker",
                            {"receive_to_publish_ms": latency_ms})
            self.diagnostics.publish(
                ROS_MESSAGES.diagnostics(self.get_clock().now().nanoseconds, [status]))


    def finish(self) -> None:
        """Log every step's latency, as the controller does."""
        self.get_logger().info(
            f"odometry receive -> command publish over {self.latency.summary()}")


def main(args: list[str] | None = None) -> int:
    """Run the echo node until SIGINT/SIGTERM."""
    return run_node(Echo, args)


if __name__ == "__main__":
    raise SystemExit(main())
