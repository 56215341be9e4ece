# SPDX-License-Identifier: Apache-2.0
"""The replay node: publishes a bag's messages on their topics with the recorded timing.

Each topic is republished with the QoS recorded in the bag (a transient_local topic such as
``reference_path`` stays latched for late subscribers) and its serialized bytes unchanged.
Message ``i`` goes out ``(t_i - t_start) / rate`` seconds of wall time after the start.

Parameters: ``bag_path``; ``rate`` (speed factor, default 1); ``start_offset`` (s of bag time
skipped at the start). A latched topic's state at the start is sent first: its latest message
before the start offset, else its first message (a recorder that discovered the publisher
late logged it late; the subscribers of the run had it from the start).
``paused`` (send the latched topics' state, then wait until the parameter is set false, as
``ros2 bag play --start-paused`` waits for its resume: resume once the subscribers have
connected on their side, which DDS does on its own after the publisher sees them, and have
taken the latched state); ``loop``; ``topics``
(default: all); ``remappings`` (``FROM:=TO`` bag topic names, on top of
ROS's own ``--ros-args -r``); ``clock`` (publish ``/clock`` with each message's log time, and
leave a recorded ``/clock`` out); ``wait_for_subscribers`` (s to wait, before starting, for
every non-latched topic, ``/clock`` included, to have a subscriber; 0: start at once). The
node exits when the bag has been played (unless ``loop``).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMessage

from mpc_tracker.bag import BagError, BagReader
from mpc_tracker.bag.metadata import TopicMetadata
from mpc_tracker.nodes.bag_ros import UnknownTypeError, message_class, publisher_profile
from mpc_tracker.nodes.fastdds_profiles import PUBLISHER_PROFILES
from mpc_tracker.nodes.qos import ROS_MESSAGES, last_messages_delivered, qos_profile
from mpc_tracker.nodes.runner import run_fallible_node
from mpc_tracker.topics import CLOCK

CLOCK_TOPIC = "/clock"
POLL = 0.05  # s: longest sleep, so a stop request is seen quickly


def parse_remappings(items: list[str]) -> dict[str, str]:
    """``FROM:=TO`` strings as a mapping; BagError for a malformed entry."""
    mapping = {}
    for item in items:
        source, separator, target = item.partition(":=")
        if not separator or not source or not target:
            raise BagError(f"remapping {item!r} is not FROM:=TO")
        mapping[source] = target
    return mapping


class Replay(Node):
    """Plays one bag onto the graph."""

    def __init__(self) -> None:
        super().__init__("replay")
        describe = ParameterDescriptor
        path = self.declare_parameter("bag_path", "", describe(description="Bag to play")).value
        self.rate = float(self.declare_parameter(
            "rate", 1.0, describe(description="Playback speed factor")).value)
        self.start_offset = float(self.declare_parameter(
            "start_offset", 0.0, describe(description="Bag seconds to skip at the start")).value)
        self.loop = bool(self.declare_parameter(
            "loop", False, describe(description="Play the bag again at its end")).value)
        selected = [t for t in self.declare_parameter(
            "topics", [""], describe(description="Topics to play (default: all)")).value if t]
        remappings = parse_remappings([r for r in self.declare_parameter(
            "remappings", [""], describe(description="FROM:=TO topic remappings")).value if r])
        self.publish_clock = bool(self.declare_parameter(
            "clock", False, describe(description="Publish /clock from the log times")).value)
        self.wait_for_subscribers = float(self.declare_parameter(
            "wait_for_subscribers", 0.0,
            describe(description="Seconds to wait for subscribers before playing")).value)
        self._resumed = threading.Event()
        if not self.declare_parameter(
                "paused", False,
                describe(description="Wait to play until this is set false")).value:
            self._resumed.set()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if not path:
            raise BagError("parameter bag_path is empty: which bag should be played?")
        if not self.rate > 0.0:
            raise BagError(f"rate must be positive, got {self.rate}")
        if self.start_offset < 0.0:
            raise BagError(f"start_offset must not be negative, got {self.start_offset}")

        self.reader = BagReader(path).open()
        topics = self.reader.topics
        unknown = sorted(set(selected) - set(topics))
        if unknown:
            raise BagError(f"bag {self.reader.directory} has no topic {', '.join(unknown)}")
        names = [n for n in (selected or list(topics))
                 if not (self.publish_clock and n == CLOCK_TOPIC)]
        self.outputs: dict[str, Any] = {}
        self.latched: set[str] = set()
        for name in names:
            self._create_publisher(name, topics[name], remappings.get(name, name))
        if not self.outputs:
            raise BagError(f"bag {self.reader.directory}: no topic to play")
        self.clock_publisher = None
        if self.publish_clock:
            self.clock_publisher = self.create_publisher(
                ClockMessage, CLOCK_TOPIC, qos_profile(CLOCK.qos)
            )
        duration = self.reader.metadata.duration_ns * 1e-9
        if self.start_offset > duration:
            self.get_logger().warning(
                f"start_offset {self.start_offset:g} s is past the end of the bag "
                f"({duration:g} s): only the latched topics' last messages are played")
        self.done = False
        self.error = ""
        self.played = 0
        self.expected = 0  # messages of the current pass that should go out
        self.pass_played = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._play, name="replay", daemon=True)
        self._thread.start()

    def _create_publisher(self, name: str, topic: TopicMetadata, target: str) -> None:
        try:
            cls = message_class(topic.message_type)
        except UnknownTypeError as error:
            self.get_logger().error(f"not playing {name}: {error}")
            return
        profile = publisher_profile(topic.offered_qos_profiles)
        self.outputs[name] = self.create_publisher(cls, target, profile)
        if topic.offered_qos_profiles and all(
            p["durability"] == "transient_local" for p in topic.offered_qos_profiles
        ):
            self.latched.add(name)

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == "paused" and parameter.value is False:
                self.get_logger().info("resumed")
                self._resumed.set()
        return SetParametersResult(successful=True)

    # -- playing (own thread; publishing is thread-safe) ------------------------------------
    def _sleep_until(self, deadline: float) -> bool:
        """Wait until ``deadline`` (monotonic); False if a stop was requested."""
        while not self._stop.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                return True
            self._stop.wait(min(remaining, POLL))
        return False

    def _wait_for_subscribers(self) -> None:
        if self.wait_for_subscribers <= 0.0:
            return
        deadline = time.monotonic() + self.wait_for_subscribers
        publishers = {n: p for n, p in self.outputs.items() if n not in self.latched}
        if self.clock_publisher is not None:  # /clock is volatile too: its first tick counts
            publishers["/clock"] = self.clock_publisher
        waiting = list(publishers)
        while waiting and time.monotonic() < deadline and not self._stop.is_set():
            waiting = [n for n in waiting if publishers[n].get_subscription_count() == 0]
            self._stop.wait(0.02)
        if waiting:
            self.get_logger().warning(f"playing without subscribers on {', '.join(waiting)}")

    def _send(self, topic: str, log_time_ns: int, data: bytes) -> None:
        if self.clock_publisher is not None:
            self.clock_publisher.publish(ROS_MESSAGES.clock(log_time_ns))
        self.outputs[topic].publish(data)
        self.played += 1
        self.pass_played += 1

    def _play(self) -> None:
        try:
            self._wait_for_subscribers()
            latched = self._send_latched_state()
            while not self._resumed.is_set() and not self._stop.is_set():
                self._resumed.wait(POLL)
            while not self._stop.is_set():
                self._play_once(latched)
                latched = None
                if not self.loop:
                    break
        except BagError as error:
            self.error = (f"{error} (played {self.pass_played} of {self.expected} messages"
                          f"{' of this pass' if self.loop else ''})")
            self.get_logger().error(f"replay stopped: {self.error}")
        finally:
            self.done = True

    @property
    def _begin_ns(self) -> int:
        """Bag time (ns) the play starts at."""
        return self.reader.metadata.starting_time_ns + int(round(self.start_offset * 1e9))

    def _send_latched_state(self) -> dict[str, Any]:
        """Send the latched topics' state at the start; returns the messages sent, by topic.

        The latest message before the start offset, else the first one (which a late-joining
        recorder logged late). Starts a pass: its counts begin here.
        """
        begin = self._begin_ns
        topics = self.reader.topics
        self.expected = sum(topics[name].message_count for name in self.outputs)
        self.pass_played = 0
        initial: dict[str, Any] = {}
        for message in self.reader.messages(sorted(self.latched)):
            if message.log_time_ns < begin or message.topic not in initial:
                initial[message.topic] = message
            elif len(initial) == len(self.latched):
                break
        for message in initial.values():
            self._send(message.topic, max(message.log_time_ns, begin), message.data)
        return {message.topic: message for message in initial.values()}

    def _play_once(self, sent_first: dict[str, Any] | None = None) -> None:
        """One pass over the bag; ``sent_first``: its latched state, if sent already."""
        begin = self._begin_ns
        started = time.monotonic()
        if sent_first is None:
            sent_first = self._send_latched_state()
        sent_first = dict(sent_first)
        for message in self.reader.messages(list(self.outputs)):
            if message == sent_first.get(message.topic):
                del sent_first[message.topic]  # sent already, counted once
                continue
            if message.log_time_ns < begin:
                self.expected -= 1  # skipped by start_offset
                continue
            due = started + (message.log_time_ns - begin) * 1e-9 / self.rate
            if not self._sleep_until(due):
                return
            self._send(message.topic, message.log_time_ns, message.data)

    def finish(self) -> None:
        """Stop playing and close the bag; a bag not played to its end is an error."""
        interrupted = not self.done
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.reader.close()
        summary = f"played {self.pass_played} of {self.expected} messages"
        if not interrupted and not self.error:  # as the simulator: the last get repaired
            last_messages_delivered(self, (*self.outputs.values(), self.clock_publisher))
        if interrupted:
            self.get_logger().info(f"stopped: {summary}")
        elif not self.error and self.pass_played < self.expected:
            self.error = f"{summary}: the bag ended early"
            self.get_logger().error(self.error)
        elif not self.error:
            self.get_logger().info(summary)


def main(args: list[str] | None = None) -> int:
    """Run the replay; exit code 1 when the bag cannot be played."""
    return run_fallible_node(Replay, "replay", (BagError,), args, PUBLISHER_PROFILES)


if __name__ == "__main__":
    sys.exit(main())
