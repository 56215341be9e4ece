# SPDX-License-Identifier: Apache-2.0
"""What only the nodes need from rclpy: QoS profiles of topics, messages of rclpy's classes.

Conversions themselves live in :mod:`mpc_tracker.messages`; here its builder is bound to the
message packages' classes, which rclpy serializes when a node publishes.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mpc_tracker.messages import MessageBuilder, rclpy_types
from mpc_tracker.topics import QosSpec

# Builds rclpy messages (e.g. ``ROS_MESSAGES.odometry(...)``) for publishing.
ROS_MESSAGES = MessageBuilder(rclpy_types)


def qos_profile(spec: QosSpec, transient_local: bool | None = None, depth: int | None = None
                ) -> QoSProfile:
    """The rclpy profile of a topic's QoS.

    Durability and depth can be overridden: by a parameter, or by a recorder's deeper queue.
    """
    latched = spec.transient_local if transient_local is None else transient_local
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth if depth is None else depth,
        reliability=ReliabilityPolicy.RELIABLE if spec.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


# s (wall) a node that ended its own work waits for its last messages' acknowledgement: a
# reliable writer repairs a lost sample only while it lives, and a recorder busy with a
# lockstep run's backlog lost the simulator's last 6 odometry messages so (1 test of 207,
# under load). Below the runner's 4 s teardown report.
FINAL_ACK_LIMIT = 2.0


def unacknowledged(publishers: Iterable[Any], limit: float) -> str | None:
    """The first topic whose reliable subscribers did not acknowledge all within ``limit`` s.

    None when all did (best-effort ones at once). A node exiting right after its last
    publish must wait so: a reliable writer repairs a lost sample only while it lives.
    """
    deadline = time.monotonic() + limit
    for publisher in publishers:
        if publisher is None:
            continue
        left = max(0.0, deadline - time.monotonic())
        if not publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
            return str(publisher.topic_name)
    return None


def last_messages_delivered(node: Any, publishers: Iterable[Any]) -> float | None:
    """Wait (up to FINAL_ACK_LIMIT) for the last messages' acknowledgement: the seconds taken.

    None, with a WARN line of the node's, when a subscriber did not acknowledge in time.
    """
    started = time.monotonic()
    topic = unacknowledged(publishers, FINAL_ACK_LIMIT)
    if topic is not None:
        node.get_logger().warning(f"{topic}: not every subscriber acknowledged the last "
                                  f"messages within {FINAL_ACK_LIMIT:g} s")
        return None
    return time.monotonic() - started
