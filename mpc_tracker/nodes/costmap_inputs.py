# SPDX-License-Identifier: Apache-2.0
"""The costmap and the transforms that place it, read off the controller's executor.

/tf carries every transform of the robot, most at the odometry's rate (robot_localization
publishes ``odom -> base_link`` with each odometry; our simulator too), and on the
controller's single-threaded executor each message was one more wake-up of the control loop:
about +1.2 ms of CPU per odometry at 50 Hz, +0.2 to +0.75 ms median latency
(``benchmarks/latency.py --costmap``), for transforms mostly not needed. Here a second node,
spun by its own executor in a thread, subscribes to the costmap, its updates, /tf and
/tf_static and queues their fields; the control thread takes the queue before each step
(:meth:`CostmapInputs.take`), so the control loop's state is only touched by one thread, and
a step sees every costmap and transform that had arrived when it began. As tf2's listener
does (its own node and thread), but with the topic names the controller resolves: its
namespace and the user's remaps (``-r local_costmap/costmap:=...``, ``-r /tf:=tf``) hold.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.executors import (
    ExternalShutdownException,
    ShutdownException,
    SingleThreadedExecutor,
)
from rclpy.node import Node

from mpc_tracker.messages import grid_fields, grid_update_fields, transform_fields
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import COSTMAP, COSTMAP_UPDATES, TF, TF_STATIC, TF_STATIC_SUBSCRIPTION

COSTMAP_FIELDS, UPDATE_FIELDS, TRANSFORM_FIELDS = "costmap", "update", "transform"
SPIN_PERIOD = 0.1  # s: how soon the thread sees a close
# At most this many inputs wait for the control thread (about 20 s of /tf at 50 Hz with no
# step taking them); older ones are dropped first.
QUEUE_LENGTH = 1000


class CostmapInputs:
    """A node of its own in a thread: costmap, costmap updates and transforms, queued.

    ``grid_update_type`` / ``transform_type``: the message classes, or None where the
    interfaces are not installed (then those topics are not read).
    """

    def __init__(self, node: Node, grid_type: type, grid_update_type: type | None,
                 transform_type: type | None) -> None:
        self._queue: deque[tuple[str, dict[str, Any]]] = deque(maxlen=QUEUE_LENGTH)
        self._closing = threading.Event()
        self.node = Node(f"{node.get_name()}_costmap_inputs", namespace=node.get_namespace(),
                         context=node.context, use_global_arguments=False,
                         start_parameter_services=False)

        def queue(kind: str, fields: Callable[[Any], dict[str, Any]]) -> Callable[[Any], None]:
            return lambda msg: self._queue.append((kind, fields(msg)))

        self.topics = [node.resolve_topic_name(COSTMAP.name)]
        self.node.create_subscription(grid_type, self.topics[0],
                                      queue(COSTMAP_FIELDS, grid_fields),
                                      qos_profile(COSTMAP.qos))
        if grid_update_type is not None:
            self.topics.append(node.resolve_topic_name(COSTMAP_UPDATES.name))
            self.node.create_subscription(grid_update_type, self.topics[-1],
                                          queue(UPDATE_FIELDS, grid_update_fields),
                                          qos_profile(COSTMAP_UPDATES.qos))
        if transform_type is not None:
            for spec, qos, static in ((TF, TF.qos, False),
                                      (TF_STATIC, TF_STATIC_SUBSCRIPTION, True)):
                self.topics.append(node.resolve_topic_name(spec.name))
                self.node.create_subscription(
                    transform_type, self.topics[-1],
                    lambda msg, static=static: self._queue.extend(
                        (TRANSFORM_FIELDS, transform_fields(t, static)) for t in msg.transforms),
                    qos_profile(qos))
        self._executor = SingleThreadedExecutor(context=node.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, name="costmap_inputs", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._closing.is_set() and self._executor.context.ok():
                self._executor.spin_once(timeout_sec=SPIN_PERIOD)
        except (ExternalShutdownException, ShutdownException):  # shutting down: done
            pass

    def take(self) -> list[tuple[str, dict[str, Any]]]:
        """The queued inputs, oldest first, as (kind, fields): each taken once."""
        taken = []
        while True:
            try:
                taken.append(self._queue.popleft())
            except IndexError:
                return taken

    def close(self) -> None:
        """Stop the thread, then destroy the node."""
        self._closing.set()
        self._thread.join(timeout=2.0 + SPIN_PERIOD)
        self._executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
