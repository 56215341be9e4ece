# SPDX-License-Identifier: Apache-2.0
"""The costmap and the transforms that place it, taken before each step instead of woken for.

/tf carries every transform of the robot, most at the odometry's rate (robot_localization
publishes ``odom -> base_link`` with each odometry; our simulator too). As subscriptions of
the controller's executor, each /tf message woke it once more: profiled with py-spy in
``benchmarks/latency.py --costmap`` (the simulator's /tf at 50 Hz), +1.1 to +1.3 ms of CPU per
odometry, most of it rclpy's executor waking and dispatching (+349 of 2391 samples) and
deserializing (+79), against +186 for the collision check itself; read in a thread of their
own they cost the same CPU and no less latency (measured: +0.4 to +2.1 ms median). Here the
subscriptions belong to a node no executor spins: their DDS readers keep what arrives (the
topics' depths: 100 transforms, the newest costmap) and the control thread takes it all after
each step's command is out, for the next step, and at each idle tick
(:meth:`CostmapInputs.take`), in the order it arrived, so no message wakes the loop, reading
them is not in the odometry -> command latency, and the loop's state stays one thread's. Taken
before the step instead, the latency grew by 1.0-1.5 ms median (3 rounds), the CPU by 0-0.9 ms
per odometry. The topic names are the
controller's resolved ones: its namespace and the user's remaps (``-r
local_costmap/costmap:=...``, ``-r /tf:=tf``) hold.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.exceptions import InvalidHandle
from rclpy.node import Node
from rclpy.subscription import Subscription

from mpc_tracker.messages import grid_fields, grid_update_fields, transform_fields
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.topics import COSTMAP, COSTMAP_UPDATES, TF, TF_STATIC, TF_STATIC_SUBSCRIPTION

COSTMAP_FIELDS, UPDATE_FIELDS, TRANSFORM_FIELDS = "costmap", "update", "transform"


def take_message(subscription: Subscription) -> tuple[Any, dict[str, Any]] | None:
    """The oldest message waiting in ``subscription``'s reader and its info; None: none.

    rclpy has no public take: this is the call its executor makes for a ready subscription
    (``Executor._take_subscription``: ``sub.handle.take_message(sub.msg_type, sub.raw)``),
    checked against rclpy 7.1.5 (Jazzy); test_costmap_inputs.py fails if it changes.
    """
    try:
        with subscription.handle:
            taken: tuple[Any, dict[str, Any]] | None = subscription.handle.take_message(
                subscription.msg_type, subscription.raw)
            return taken
    except InvalidHandle:  # destroyed: nothing more comes
        return None


class CostmapInputs:
    """Costmaps, costmap updates and transforms, kept by readers no executor waits on.

    ``grid_update_type`` / ``transform_type``: the message classes, or None where the
    interfaces are not installed (then those topics are not read).
    """

    def __init__(self, node: Node, grid_type: type, grid_update_type: type | None,
                 transform_type: type | None) -> None:
        self.node = Node(f"{node.get_name()}_costmap_inputs", namespace=node.get_namespace(),
                         context=node.context, use_global_arguments=False,
                         start_parameter_services=False)
        # (kind, subscription, its message's fields): what take() reads, in this order
        self._readers: list[tuple[str, Subscription, Callable[[Any], list[dict[str, Any]]]]] = []
        self._read(node, COSTMAP.name, grid_type, COSTMAP.qos, COSTMAP_FIELDS,
                   lambda msg: [grid_fields(msg)])
        if grid_update_type is not None:
            self._read(node, COSTMAP_UPDATES.name, grid_update_type, COSTMAP_UPDATES.qos,
                       UPDATE_FIELDS, lambda msg: [grid_update_fields(msg)])
        if transform_type is not None:
            self._read(node, TF.name, transform_type, TF.qos, TRANSFORM_FIELDS,
                       lambda msg: [transform_fields(t, False) for t in msg.transforms])
            self._read(node, TF_STATIC.name, transform_type, TF_STATIC_SUBSCRIPTION,
                       TRANSFORM_FIELDS,
                       lambda msg: [transform_fields(t, True) for t in msg.transforms])

    def _read(self, node: Node, name: str, message_type: type, qos: Any, kind: str,
              fields: Callable[[Any], list[dict[str, Any]]]) -> None:
        subscription = self.node.create_subscription(
            message_type, node.resolve_topic_name(name), _never_called, qos_profile(qos))
        self._readers.append((kind, subscription, fields))

    @property
    def topics(self) -> list[str]:
        """The resolved topic names read."""
        return [subscription.topic_name for _, subscription, _ in self._readers]

    def take(self) -> list[tuple[str, dict[str, Any]]]:
        """Everything that arrived since the last take, as (kind, fields), in arrival order.

        The order matters between a costmap and its updates (an update changes the grid in
        force when it came) and between transforms of one link (the newest holds).
        """
        arrived: list[tuple[int, int, str, dict[str, Any]]] = []
        for kind, subscription, fields in self._readers:
            while (taken := take_message(subscription)) is not None:
                message, info = taken
                received = int(info.get("received_timestamp", 0))
                arrived += [(received, len(arrived), kind, f) for f in fields(message)]
        arrived.sort(key=lambda item: (item[0], item[1]))
        return [(kind, f) for _, _, kind, f in arrived]

    def close(self) -> None:
        """Destroy the node and its readers."""
        self.node.destroy_node()


def _never_called(_message: Any) -> None:
    """The readers' callback: no executor spins their node."""
