# SPDX-License-Identifier: Apache-2.0
"""The recorder node: writes the topics of a run (or any topics) into a rosbag2 MCAP bag.

Messages are recorded as the serialized bytes received (no deserialize/serialize round trip),
with the QoS their publishers offer and the receive time on the node's clock as log time (sim
time under ``use_sim_time``). The run's own topics are subscribed at once (cmd_vel as
TwistStamped, switched to the type its publishers offer, unstamped Twist, before its first
message); any other topic as soon as a publisher of it appears, with the type and QoS the
graph reports. Chunks reach the
file at least every ``flush_period`` seconds of wall time; SIGINT/SIGTERM finish the bag
(summary, metadata.yaml); after a SIGKILL ``mpc-tracker bag repair BAG`` rebuilds it from the
flushed chunks.

Parameters: ``bag_path`` (a new directory; default ``rosbag2_<date>-<time>``), ``topics``
(default: the run's topics), ``compression`` (``none`` or ``zstd``), ``flush_period`` (s),
``queue_depth``, ``custom_data`` (``KEY=VALUE`` strings stored in metadata.yaml).
"""

from __future__ import annotations

import functools
import sys
import time
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import InvalidTopicNameException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.validate_topic_name import validate_topic_name

from mpc_tracker.bag import BagError, BagWriter
from mpc_tracker.bag.metadata import qos_from_spec
from mpc_tracker.bag.run_bag import ALL_RUN_TOPICS, COMMAND_TOPICS, RUN_TOPICS
from mpc_tracker.bag.serialization import definition
from mpc_tracker.nodes.bag_ros import (
    UnknownTypeError,
    message_class,
    profile_to_bag,
    subscription_profile,
)
from mpc_tracker.nodes.qos import qos_profile
from mpc_tracker.nodes.runner import run_fallible_node
from mpc_tracker.topics import TopicSpec

DISCOVERY_PERIOD = 0.1  # s between looks at the graph for topics not yet recorded
DRAIN_LIMIT = 2.0  # s (wall) spent at most on queued messages when stopping


DEFAULT_TOPICS = [topic.relative_name() for topic in RUN_TOPICS]


def parse_custom_data(items: list[str]) -> dict[str, str]:
    """``KEY=VALUE`` strings as a mapping; BagError for an item without ``=``."""
    custom = {}
    for item in items:
        key, separator, value = item.partition("=")
        if not separator or not key:
            raise BagError(f"custom_data entry {item!r} is not KEY=VALUE")
        custom[key] = value
    return custom


class Recorder(Node):
    """Subscribes to the requested topics and records them.

    A topic of a run (:data:`~mpc_tracker.bag.run_bag.ALL_RUN_TOPICS`: the default topics and
    ackermann_cmd) is subscribed at once with the type and QoS the nodes use, so nothing is
    missed when a lockstep run starts right away; any other topic as soon as the graph shows a
    publisher of it. The offered QoS written to
    the bag is what the graph reports for the publishers when the first message arrives.
    """

    def __init__(self) -> None:
        super().__init__("recorder")
        describe = ParameterDescriptor
        path = self.declare_parameter(
            "bag_path", "", describe(description="New bag directory (never overwritten)")
        ).value
        requested = self.declare_parameter(
            "topics", DEFAULT_TOPICS, describe(description="Topics to record")
        ).value
        compression = self.declare_parameter(
            "compression", "none", describe(description="Chunk compression: none or zstd")
        ).value
        flush_period = float(self.declare_parameter(
            "flush_period", 0.5,
            describe(description="Largest wall time (s) a message waits before reaching the file"),
        ).value)
        self.queue_depth = int(self.declare_parameter(
            "queue_depth", 1000, describe(description="Subscription queue depth per topic")
        ).value)
        custom = list(self.declare_parameter(
            "custom_data", [""], describe(description="KEY=VALUE pairs for metadata.yaml")
        ).value)
        if not path:
            path = time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self.wanted = [self._resolve(name) for name in requested if name]
        if not 0.0 < flush_period <= 1.0:
            raise BagError(f"flush_period must be in (0, 1] s, got {flush_period}")
        if self.queue_depth < 1:
            raise BagError(f"queue_depth must be at least 1, got {self.queue_depth}")
        self.writer = BagWriter(
            path,
            compression=compression,
            flush_period=flush_period,
            custom_data=parse_custom_data([c for c in custom if c]),
        ).open()
        known = {topic.name(self.get_namespace()): topic.spec for topic in ALL_RUN_TOPICS}
        self._known: dict[str, TopicSpec] = {n: known[n] for n in self.wanted if n in known}
        self._subscribed: dict[str, str] = {}  # topic -> type
        self._taps: dict[str, Any] = {}  # topic -> subscription
        # Run topics sent as more than one type (cmd_vel: TwistStamped or Twist, as the
        # controller's command_type says): the type follows the publishers until a message came.
        retyped = {t.spec.name for t in COMMAND_TOPICS
                   if sum(o.spec.name == t.spec.name for o in COMMAND_TOPICS) > 1}
        self._retype = {n for n, spec in self._known.items() if spec.name in retyped}
        self._skipped: set[str] = set()
        self.done = False
        self.error = ""
        for name, spec in self._known.items():
            self._subscribe(name, spec.message_type, qos_profile(spec.qos, depth=self.queue_depth))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD, self._discover, clock=steady)
        self.create_timer(flush_period / 2.0, self._flush, clock=steady)
        self.get_logger().info(f"recording {len(self.wanted)} topics into {self.writer.path}")
        self._discover()

    def _resolve(self, name: str) -> str:
        """The full name of a requested topic; BagError (before any file exists) if invalid."""
        try:
            validate_topic_name(name)
            return self.resolve_topic_name(name)
        except (InvalidTopicNameException, _rclpy.RCLError) as error:
            reason = str(error).split(", at ")[0].splitlines()[0].rstrip(": ")
            raise BagError(f"topics: {name!r} is not a valid topic name ({reason})") from None

    # -- subscriptions -------------------------------------------------------------------
    def _discover(self) -> None:
        """Subscribe to every other wanted topic that has a publisher now."""
        for name in self.wanted:
            if name in self._retype and not self.done:
                self._follow_type(name)
            if name in self._subscribed or name in self._skipped or self.done:
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            types = sorted({info.topic_type for info in publishers})
            if len(types) != 1:
                self._skip(name, f"publishers disagree on the type ({', '.join(types)})")
                continue
            offered = [profile_to_bag(info.qos_profile) for info in publishers]
            self._subscribe(name, types[0], subscription_profile(offered, self.queue_depth))

    def _follow_type(self, name: str) -> None:
        """Re-subscribe a run topic as the one other type all its publishers offer."""
        if self.writer.has_topic(name):  # its first message came: the type is settled
            self._retype.discard(name)
            return
        types = {info.topic_type for info in self.get_publishers_info_by_topic(name)}
        if len(types) != 1 or types == {self._subscribed.get(name)}:
            return
        (type_name,) = types
        self.destroy_subscription(self._taps.pop(name))
        del self._subscribed[name]
        self._subscribe(name, type_name, qos_profile(self._known[name].qos,
                                                     depth=self.queue_depth))
        self.get_logger().info(f"{name} is published as {type_name}: subscribed as that")

    def _subscribe(self, name: str, type_name: str, qos: QoSProfile) -> None:
        try:
            cls = message_class(type_name)
        except UnknownTypeError as error:
            self._skip(name, str(error))
            return
        self._taps[name] = self.create_subscription(
            cls, name, functools.partial(self._on_message, name, type_name), qos, raw=True
        )
        self._subscribed[name] = type_name

    def _skip(self, name: str, reason: str) -> None:
        self._skipped.add(name)
        self.get_logger().error(f"not recording {name}: {reason}")

    def _add_to_bag(self, name: str, type_name: str) -> None:
        """Declare the topic in the bag with the QoS its publishers offer now."""
        publishers = [info for info in self.get_publishers_info_by_topic(name)
                      if info.topic_type == type_name]
        offered = [profile_to_bag(info.qos_profile) for info in publishers]
        if not offered and name in self._known:
            offered = [qos_from_spec(self._known[name].qos)]
        type_hash = str(publishers[0].topic_type_hash) if publishers else ""
        self.writer.add_topic(
            name, type_name, offered, definition(type_name),
            type_hash=type_hash if type_hash.startswith("RIHS01_") else None,
        )
        self.get_logger().info(f"recording {name} ({type_name})")

    # -- recording -----------------------------------------------------------------------
    def _on_message(self, topic: str, type_name: str, data: bytes, info: dict[str, int]
                    ) -> None:
        if self.done or topic in self._skipped:
            return
        received = self.get_clock().now().nanoseconds
        try:
            if not self.writer.has_topic(topic):
                self._add_to_bag(topic, type_name)
            self.writer.write(
                topic, received, data,
                publish_time_ns=info.get("source_timestamp"),
                sequence=info.get("publication_sequence_number", 0),
            )
        except BagError as error:
            if self.writer.is_open:  # this topic's definition is missing: skip it
                self._skip(topic, str(error))
            else:
                self._fail(str(error))

    def _flush(self) -> None:
        if self.done or not self.writer.is_open:
            return
        try:
            self.writer.flush_if_due()
        except BagError as error:
            self._fail(str(error))

    def _fail(self, reason: str) -> None:
        if not self.error:
            self.error = reason
            self.get_logger().error(f"recording stopped: {reason}")
        self.done = True

    def _drain(self) -> int:
        """Record what the middleware received but the executor has not handed over yet."""
        deadline = time.monotonic() + DRAIN_LIMIT
        taken = 0
        pending = True
        while pending and not self.done and time.monotonic() < deadline:
            pending = False
            for subscription in list(self._taps.values()):
                with subscription.handle:
                    message = subscription.handle.take_message(subscription.msg_type, True)
                if message is not None:
                    subscription.callback(*message)
                    taken += 1
                    pending = True
        return taken

    def finish(self) -> None:
        """Record what is still queued, then complete the bag: summary, metadata.yaml."""
        if not self.writer.is_open:
            return
        self._drain()
        try:
            metadata = self.writer.close()
        except BagError as error:
            self._fail(str(error))
            return
        self.get_logger().info(
            f"wrote {self.writer.path}: {metadata.message_count} messages on "
            f"{len(metadata.topics)} topics"
        )


def main(args: list[str] | None = None) -> int:
    """Run the recorder; exit code 1 when the bag could not be written."""
    return run_fallible_node(Recorder, "recorder", (BagError,), args)


if __name__ == "__main__":
    sys.exit(main())
