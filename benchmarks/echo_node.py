# SPDX-License-Identifier: Apache-2.0
"""A node that answers every odometry at once with a stop command carrying the odometry's stamp.

The floor of benchmarks/latency.py: the same rclpy executor loop as the package's nodes
(:func:`mpc_tracker.nodes.runner.run_node`), the same topics and QoS, the same DDS, and no
work in between. The controller's latency above this floor is its own.
"""

from __future__ import annotations

from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node

from mpc_tracker.nodes.conversions import qos_profile
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.topics import COMMAND_VELOCITY, ODOMETRY


class Echo(Node):
    """Odometry in, a zero TwistStamped with the same stamp out."""

    def __init__(self) -> None:
        super().__init__("echo")
        self.publisher = self.create_publisher(
            TwistStamped, COMMAND_VELOCITY.name, qos_profile(COMMAND_VELOCITY.qos)
        )
        self.create_subscription(Odometry, ODOMETRY.name, self._on_odometry,
                                 qos_profile(ODOMETRY.qos))

    def _on_odometry(self, msg: Odometry) -> None:
        reply = TwistStamped()
        reply.header.stamp = msg.header.stamp
        reply.header.frame_id = msg.child_frame_id
        self.publisher.publish(reply)


def main(args: list[str] | None = None) -> int:
    """Run the echo node until SIGINT/SIGTERM."""
    return run_node(Echo, args)


if __name__ == "__main__":
    raise SystemExit(main())
