# SPDX-License-Identifier: Apache-2.0
"""ROS 2 messages without rclpy: definitions for MCAP schemas, and CDR in and out.

The typestore is rosbags' ROS 2 Jazzy store, which holds the standard message packages. A type
it lacks is loaded from the ``.msg`` files that every ROS 2 message package installs into
``share/<package>/msg`` (found through ``AMENT_PREFIX_PATH`` and this interpreter's prefix),
with the referenced types listed in the package's ``.json`` type description.
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mpc_tracker.bag.errors import BagError

ROS2MSG = "ros2msg"


@dataclass(frozen=True)
class MessageDefinition:
    """What an MCAP schema and rosbag2's metadata need to know about a message type."""

    type_name: str  # e.g. nav_msgs/msg/Odometry
    text: str  # the .msg text with its dependencies, rosbag2's concatenated form
    type_hash: str  # RIHS01_...
    encoding: str = ROS2MSG


@functools.cache
def typestore() -> Any:
    """The shared typestore (rosbags, ROS 2 Jazzy types, plus any types loaded since)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def share_directories() -> list[Path]:
    """``share`` directories of the ament prefixes and of this interpreter's prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix]
    seen: list[Path] = []
    for prefix in prefixes:
        share = Path(prefix) / "share"
        if share.is_dir() and share not in seen:
            seen.append(share)
    return seen


def _interface_file(type_name: str, suffix: str) -> Path | None:
    package, kind, name = _split_type(type_name)
    for share in share_directories():
        path = share / package / kind / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


def _split_type(type_name: str) -> tuple[str, str, str]:
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise BagError(f"'{type_name}' is not a ROS 2 message type name (package/msg/Name)")
    return parts[0], parts[1], parts[2]


def _load_type(type_name: str) -> None:
    """Register ``type_name`` and the types it references from installed interface files."""
    from rosbags.typesys import TypesysError, get_types_from_msg

    store = typestore()
    description = _interface_file(type_name, ".json")
    names = [type_name]
    if description is not None:
        try:
            hashes = json.loads(description.read_text())["type_hashes"]
            names = [entry["type_name"] for entry in hashes]
        except (OSError, ValueError, KeyError, TypeError):
            names = [type_name]
    types: dict[str, Any] = {}
    for name in names:
        if name in store.fielddefs:
            continue
        path = _interface_file(name, ".msg")
        if path is None:
            raise BagError(f"no definition of message type {name} is installed")
        try:
            types.update(get_types_from_msg(path.read_text(), name))
        except (OSError, TypesysError) as error:
            raise BagError(f"cannot parse {path}: {error}") from None
    try:
        store.register(types)
    except TypesysError as error:
        raise BagError(f"cannot register {type_name}: {error}") from None


def definition(type_name: str) -> MessageDefinition:
    """The schema of ``type_name`` (e.g. ``nav_msgs/msg/Odometry``)."""
    store = typestore()
    if type_name not in store.fielddefs:
        _load_type(type_name)
    try:
        text, _ = store.generate_msgdef(type_name, ros_version=2)
        type_hash = store.hash_rihs01(type_name)
    except Exception as error:  # rosbags raises several kinds for a broken type graph
        raise BagError(f"cannot build the definition of {type_name}: {error}") from None
    return MessageDefinition(type_name, text, type_hash)


def register_definition(type_name: str, text: str) -> None:
    """Make a type known from a bag's own schema text (rosbag2's concatenated .msg form)."""
    from rosbags.typesys import TypesysError, get_types_from_msg

    store = typestore()
    if type_name in store.fielddefs:
        return
    types: dict[str, Any] = {}
    separator = "=" * 80 + "\n"
    parts = text.split(separator)
    try:
        types.update(get_types_from_msg(parts[0], type_name))
        for part in parts[1:]:
            header, _, body = part.partition("\n")
            if not header.startswith("MSG: "):
                continue
            name = header[5:].strip()
            if "/msg/" not in name:
                name = name.replace("/", "/msg/", 1)
            types.update(get_types_from_msg(body, name))
        store.register({k: v for k, v in types.items() if k not in store.fielddefs})
    except TypesysError as error:
        raise BagError(f"cannot parse the schema of {type_name}: {error}") from None


def serialize(message: Any) -> bytes:
    """CDR bytes of a typestore message, as rclpy's ``serialize_message`` gives them."""
    return bytes(typestore().serialize_cdr(message, message.__msgtype__))


def deserialize(data: bytes | memoryview, type_name: str) -> Any:
    """A typestore message from CDR bytes; BagError if they do not decode as ``type_name``."""
    try:
        return typestore().deserialize_cdr(data, type_name)
    except Exception as error:  # malformed bytes raise struct/index/value errors
        raise BagError(f"a {type_name} message does not decode: {error}") from None


# -- the messages of a run -----------------------------------------------------------------
def _type(name: str) -> Any:
    return typestore().types[name]


def time_message(nanoseconds: int) -> Any:
    """builtin_interfaces/Time of a time in nanoseconds."""
    seconds, rest = divmod(int(nanoseconds), 1_000_000_000)
    return _type("builtin_interfaces/msg/Time")(sec=seconds, nanosec=rest)


def to_nanoseconds(seconds: float) -> int:
    """Seconds (float) to integer nanoseconds, rounded."""
    return int(round(seconds * 1e9))


def stamp_nanoseconds(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def header_message(nanoseconds: int, frame_id: str) -> Any:
    """std_msgs/Header."""
    return _type("std_msgs/msg/Header")(stamp=time_message(nanoseconds), frame_id=frame_id)


def quaternion_of_yaw(yaw: float) -> Any:
    """geometry_msgs/Quaternion of a rotation by ``yaw`` (rad) about z."""
    return _type("geometry_msgs/msg/Quaternion")(
        x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)
    )


def yaw_of(quaternion: Any) -> float:
    """Rotation about z (rad) of a geometry_msgs/Quaternion."""
    q = quaternion
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose_message(x: float, y: float, yaw: float) -> Any:
    """geometry_msgs/Pose in the plane."""
    point = _type("geometry_msgs/msg/Point")(x=float(x), y=float(y), z=0.0)
    return _type("geometry_msgs/msg/Pose")(position=point, orientation=quaternion_of_yaw(yaw))


def vector3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    """geometry_msgs/Vector3."""
    return _type("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def twist(linear_x: float, linear_y: float, angular_z: float) -> Any:
    """geometry_msgs/Twist in the plane."""
    return _type("geometry_msgs/msg/Twist")(
        linear=vector3(linear_x, linear_y), angular=vector3(z=angular_z)
    )


def odometry_message(
    nanoseconds: int,
    frame_id: str,
    child_frame_id: str,
    pose: tuple[float, float, float],
    velocity: tuple[float, float, float],
    pose_covariance: Sequence[float] | None = None,
    twist_covariance: Sequence[float] | None = None,
) -> Any:
    """nav_msgs/Odometry: ``pose`` (x, y, yaw); ``velocity`` (vx, vy, yaw rate), child frame."""

    def covariance(values: Sequence[float] | None) -> np.ndarray:
        return np.zeros(36) if values is None else np.asarray(values, dtype=np.float64)

    return _type("nav_msgs/msg/Odometry")(
        header=header_message(nanoseconds, frame_id),
        child_frame_id=child_frame_id,
        pose=_type("geometry_msgs/msg/PoseWithCovariance")(
            pose=pose_message(*pose), covariance=covariance(pose_covariance)
        ),
        twist=_type("geometry_msgs/msg/TwistWithCovariance")(
            twist=twist(*velocity), covariance=covariance(twist_covariance)
        ),
    )


def twist_stamped_message(
    nanoseconds: int, frame_id: str, linear_x: float, angular_z: float
) -> Any:
    """geometry_msgs/TwistStamped with linear.x and angular.z set."""
    return _type("geometry_msgs/msg/TwistStamped")(
        header=header_message(nanoseconds, frame_id), twist=twist(linear_x, 0.0, angular_z)
    )


def path_message(
    nanoseconds: int, frame_id: str, poses: Iterable[tuple[int, float, float, float]]
) -> Any:
    """nav_msgs/Path of (stamp ns, x, y, yaw) poses in ``frame_id``."""
    pose_stamped = _type("geometry_msgs/msg/PoseStamped")
    return _type("nav_msgs/msg/Path")(
        header=header_message(nanoseconds, frame_id),
        poses=[
            pose_stamped(header=header_message(stamp, frame_id), pose=pose_message(x, y, yaw))
            for stamp, x, y, yaw in poses
        ],
    )


@dataclass(frozen=True)
class Status:
    """One diagnostic_msgs/DiagnosticStatus, as plain data."""

    level: int  # 0 OK, 1 WARN, 2 ERROR, 3 STALE
    name: str
    message: str
    hardware_id: str
    values: Mapping[str, str]


def diagnostic_array_message(nanoseconds: int, statuses: Iterable[Status]) -> Any:
    """diagnostic_msgs/DiagnosticArray."""
    key_value = _type("diagnostic_msgs/msg/KeyValue")
    status_type = _type("diagnostic_msgs/msg/DiagnosticStatus")
    return _type("diagnostic_msgs/msg/DiagnosticArray")(
        header=header_message(nanoseconds, ""),
        status=[
            status_type(
                level=int(status.level),
                name=status.name,
                message=status.message,
                hardware_id=status.hardware_id,
                values=[key_value(key=str(k), value=str(v)) for k, v in status.values.items()],
            )
            for status in statuses
        ],
    )


def diagnostic_values(status: Any) -> dict[str, str]:
    """The key/value pairs of a decoded DiagnosticStatus."""
    return {item.key: item.value for item in status.values}


def clock_message(nanoseconds: int) -> Any:
    """rosgraph_msgs/Clock."""
    return _type("rosgraph_msgs/msg/Clock")(clock=time_message(nanoseconds))
