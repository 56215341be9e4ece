# SPDX-License-Identifier: Apache-2.0
"""ROS 2 messages without rclpy: definitions for MCAP schemas, and CDR in and out.

How messages are built and read is :mod:`mpc_tracker.messages`; here is what bags need on
top of rosbags. The typestore is rosbags' ROS 2 Jazzy store, which holds the standard message
packages. A type it lacks is loaded from the ``.msg`` files that every ROS 2 message package
installs into ``share/<package>/msg`` (found through ``AMENT_PREFIX_PATH`` and this
interpreter's prefix), with the referenced types listed in the package's ``.json`` type
description.
"""

from __future__ import annotations

import functools
import json
import os
import struct
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mpc_tracker.bag.errors import BagError
from mpc_tracker.messages import MessageBuilder

if TYPE_CHECKING:
    from rosbags.interfaces.typing import Typesdict
    from rosbags.typesys.store import Typestore

ROS2MSG = "ros2msg"


@dataclass(frozen=True)
class MessageDefinition:
    """What an MCAP schema and rosbag2's metadata need to know about a message type."""

    type_name: str  # e.g. nav_msgs/msg/Odometry
    text: str  # the .msg text with its dependencies, rosbag2's concatenated form
    type_hash: str  # RIHS01_...
    encoding: str = ROS2MSG


@functools.cache
def typestore() -> Typestore:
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
    types: Typesdict = {}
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
    types: Typesdict = {}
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


PLAIN_CDR_LITTLE_ENDIAN = b"\x00\x01"  # the encapsulation rclpy writes on x86 and ARM


@functools.cache
def plain_cdr_reader(type_name: str) -> Callable[[bytes], Any]:
    """The generated rosbags reader of ``type_name`` in little-endian plain CDR, called directly.

    ``typestore().deserialize_cdr`` looks the type up and slices the bytes on every call; on
    a control path woken from idle at every message that cost 60 us more. The reader raises
    ValueError for any other encapsulation and for trailing bytes, as rosbags' check does,
    and rosbags' own errors for bytes it cannot read.
    """
    store = typestore()
    msgdef = store.get_msgdef(type_name)
    read, message_class = msgdef.deserialize_cdr_le, msgdef.cls

    def read_plain_cdr(data: bytes) -> Any:
        if data[:2] != PLAIN_CDR_LITTLE_ENDIAN:
            raise ValueError(f"not little-endian plain CDR: {bytes(data[:2]).hex()}")
        message, end = read(memoryview(data)[4:], 0, message_class, store)
        if end + 4 + 3 < len(data):  # at most 3 bytes of final padding
            raise ValueError(f"{len(data) - end - 4} bytes after the {type_name}")
        return message

    return read_plain_cdr


class ReusedMessage:
    """One typestore message, changed in place and serialized again into one buffer.

    For a message sent at every control step whose size never changes (its strings fixed):
    no objects are built and nothing is sized per send, which cost 80 us a command on a
    loop woken from idle. Little-endian plain CDR, the bytes rclpy's ``serialize_message``
    gives on x86 and ARM.
    """

    def __init__(self, message: Any) -> None:
        store = typestore()
        msgdef = store.get_msgdef(message.__msgtype__)
        self.message = message
        self._store, self._write = store, msgdef.serialize_cdr_le
        self._buffer = bytearray(4 + msgdef.getsize_cdr(0, message, store))
        self._buffer[:2] = PLAIN_CDR_LITTLE_ENDIAN
        self._body = memoryview(self._buffer)[4:]

    def serialize(self) -> bytes:
        """The bytes of ``message`` as it is now; ValueError if its size changed."""
        try:
            end = self._write(self._body, 0, self.message, self._store)
        except struct.error:  # longer: it no longer fits
            end = -1
        if end != len(self._body):
            raise ValueError(f"a reused {self.message.__msgtype__} changed its size")
        return bytes(self._buffer)


# Builds typestore messages (e.g. ``BAG_MESSAGES.odometry(...)``) for :func:`serialize`.
BAG_MESSAGES = MessageBuilder(lambda name: typestore().types[name])
