# SPDX-License-Identifier: Apache-2.0
"""rclpy helpers of the recorder and replay: message classes by name, QoS to and from bags."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

from mpc_tracker.bag.metadata import INFINITE_DURATION, QosProfile
from mpc_tracker.messages import rclpy_types


class UnknownTypeError(LookupError):
    """A message type whose Python module is not installed."""


def message_class(type_name: str) -> Any:
    """The rclpy message class of ``package/msg/Name``."""
    parts = type_name.split("/")
    if len(parts) != 3:
        raise UnknownTypeError(f"'{type_name}' is not a package/msg/Name type")
    try:
        return rclpy_types(type_name)
    except (ImportError, AttributeError):
        raise UnknownTypeError(f"message type {type_name} is not installed") from None


def _duration(value: Duration) -> dict[str, int]:
    nanoseconds = value.nanoseconds
    if nanoseconds <= 0 or nanoseconds >= 2**63 - 1:
        return dict(INFINITE_DURATION)
    seconds, rest = divmod(nanoseconds, 1_000_000_000)
    return {"sec": int(seconds), "nsec": int(rest)}


def profile_to_bag(profile: QoSProfile) -> QosProfile:
    """An rclpy profile (e.g. a publisher's, from the graph) as an offered_qos_profiles entry."""
    return {
        "history": profile.history.name.lower(),
        "depth": int(profile.depth),
        "reliability": profile.reliability.name.lower(),
        "durability": profile.durability.name.lower(),
        "deadline": _duration(profile.deadline),
        "lifespan": _duration(profile.lifespan),
        "liveliness": profile.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def subscription_profile(offered: Iterable[QosProfile], depth: int) -> QoSProfile:
    """A subscription that matches every offered profile (rosbag2's adaptive choice).

    Reliable only if all publishers are reliable, transient_local only if all are, so that
    no publisher is left unmatched; a deep keep_last queue so bursts are not dropped.
    """
    offered = list(offered)
    reliable = bool(offered) and all(p["reliability"] == "reliable" for p in offered)
    latched = bool(offered) and all(p["durability"] == "transient_local" for p in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def publisher_profile(offered: Iterable[QosProfile], default_depth: int = 10) -> QoSProfile:
    """The profile to republish a recorded topic with: the first offered profile's policies."""
    offered = list(offered)
    if not offered:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=default_depth)
    first = offered[0]
    depth = int(first.get("depth", 0)) or default_depth
    latched = first["durability"] == "transient_local"
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=(ReliabilityPolicy.BEST_EFFORT if first["reliability"] == "best_effort"
                     else ReliabilityPolicy.RELIABLE),
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        liveliness=LivelinessPolicy.AUTOMATIC,
    )
