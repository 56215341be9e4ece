# SPDX-License-Identifier: Apache-2.0
"""The recorder node: writes the topics of a run (or any topics) into a rosbag2 MCAP bag.

Messages are recorded as the serialized bytes received (no deserialize/serialize round trip),
with the QoS their publishers offer and the receive time on the node's clock as log time (sim
time under ``use_sim_time``). A topic is subscribed as soon as a publisher of it appears, with
the type and QoS the graph reports. Chunks reach the file at least every ``flush_period``
seconds of wall time; SIGINT/SIGTERM finish the bag (summary, metadata.yaml); after a SIGKILL
``mpc-tracker bag repair BAG`` rebuilds it from the flushed chunks.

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
from rclpy.node import Node

from mpc_tracker.bag import BagError, BagWriter
from mpc_tracker.bag.messages import definition
from mpc_tracker.nodes.bag_ros import (
    UnknownTypeError,
    message_class,
    profile_to_bag,
    subscription_profile,
)
from mpc_tracker.nodes.runner import run_node
from mpc_tracker.run_bag import RUN_TOPICS

DISCOVERY_PERIOD = 0.1  # s between looks at the graph for topics not yet recorded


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
    """Subscribes to the requested topics as their publishers appear and records them."""

    def __init__(self) -> None:
        super().__init__("recorder")
        describe = functools.partial(ParameterDescriptor)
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
        if not 0.0 < flush_period <= 1.0:
            raise BagError(f"flush_period must be in (0, 1] s, got {flush_period}")
        self.writer = BagWriter(
            path,
            compression=compression,
            flush_period=flush_period,
            custom_data=parse_custom_data([c for c in custom if c]),
        ).open()
        self.wanted = {self.resolve_topic_name(name): name for name in requested if name}
        self._skipped: set[str] = set()
        self.done = False
        self.error = ""
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD, self._discover, clock=steady)
        self.create_timer(flush_period / 2.0, self._flush, clock=steady)
        self.get_logger().info(
            f"recording {len(self.wanted)} topics into {self.writer.path}"
        )
        self._discover()

    def _discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher now."""
        for name in self.wanted:
            if self.writer.has_topic(name) or name in self._skipped or self.done:
                continue
            publishers = self.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            try:
                self._subscribe(name, publishers)
            except (BagError, UnknownTypeError) as error:
                if isinstance(error, BagError) and not self.writer.is_open:
                    self._fail(str(error))
                    return
                self._skipped.add(name)
                self.get_logger().error(f"not recording {name}: {error}")

    def _subscribe(self, name: str, publishers: list[Any]) -> None:
        types = sorted({info.topic_type for info in publishers})
        if len(types) != 1:
            raise BagError(f"publishers disagree on the type ({', '.join(types)})")
        type_name = types[0]
        cls = message_class(type_name)
        offered = [profile_to_bag(info.qos_profile) for info in publishers]
        type_hash = str(publishers[0].topic_type_hash)
        self.writer.add_topic(
            name, type_name, offered, definition(type_name),
            type_hash=type_hash if type_hash.startswith("RIHS01_") else None,
        )
        self.create_subscription(
            cls, name, functools.partial(self._on_message, name),
            subscription_profile(offered, self.queue_depth), raw=True,
        )
        self.get_logger().info(f"recording {name} ({type_name})")

    def _on_message(self, topic: str, data: bytes, info: dict[str, int]) -> None:
        if self.done:
            return
        try:
            self.writer.write(
                topic,
                self.get_clock().now().nanoseconds,
                data,
                publish_time_ns=info.get("source_timestamp"),
                sequence=info.get("publication_sequence_number", 0),
            )
        except BagError as error:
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

    def finish(self) -> None:
        """Complete the bag: last chunk, summary, metadata.yaml."""
        if not self.writer.is_open:
            return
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
    nodes: list[Recorder] = []

    def make() -> Recorder:
        nodes.append(Recorder())
        return nodes[-1]

    try:
        code = run_node(make, args)
    except BagError as error:
        print(f"recorder: error: {error}", file=sys.stderr)
        return 1
    if nodes and nodes[-1].error:
        return 1
    return code


if __name__ == "__main__":
    sys.exit(main())
