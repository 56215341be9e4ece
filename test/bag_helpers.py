# SPDX-License-Identifier: Apache-2.0
"""Shared by the bag tests: independent readers, and small bags written for a test."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

DATA = Path(__file__).resolve().parent / "data"
REPO = Path(__file__).resolve().parents[1]


def plain(value: Any) -> Any:
    """A decoded message as nested plain Python (comparable across decoders)."""
    if isinstance(value, bytes | bytearray):
        return list(value)
    if isinstance(value, np.ndarray):
        return [plain(v) for v in value.tolist()]
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, float):
        return "nan" if math.isnan(value) else value
    if isinstance(value, int | str | bool) or value is None:
        return value
    if dataclasses.is_dataclass(value):  # rosbags; constants are upper case (fields are not)
        fields = [f.name for f in dataclasses.fields(value)
                  if not f.name.startswith("_") and not f.name.isupper()]
    else:  # mcap_ros2's dynamic classes
        fields = [f for f in value.__slots__ if not f.startswith("_")]
    return {field: plain(getattr(value, field)) for field in fields}


def read_with_rosbags(bag: Path) -> list[tuple[str, int, Any]]:
    """(topic, log time, decoded) with rosbags' AnyReader and its Jazzy typestore."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        return [
            (connection.topic, timestamp, plain(reader.deserialize(data, connection.msgtype)))
            for connection, timestamp, data in reader.messages()
        ]


def read_with_mcap(mcap_file: Path) -> list[tuple[str, int, Any]]:
    """(topic, log time, decoded) with the mcap package and mcap_ros2's decoder."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with mcap_file.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [
            (channel.topic, message.log_time, plain(decoded))
            for _, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True)
        ]


def mcap_summary(mcap_file: Path) -> Any:
    """The MCAP summary section (schemas, channels, statistics, chunk indexes)."""
    from mcap.reader import make_reader

    with mcap_file.open("rb") as stream:
        return make_reader(stream).get_summary()


def normalized(records: list[tuple[str, int, Any]]) -> list[tuple[str, int, Any]]:
    """Records sorted by (log time, topic), stable, for comparing readers' orders."""
    return sorted(records, key=lambda r: (r[1], r[0]))


CHUNK_DATA = 53  # a chunk record's compressed bytes start here (opcode, length, fields)


def chunks(mcap_file: Path) -> list:
    """The chunk indexes of an MCAP file, in file order."""
    from mcap.reader import make_reader

    with mcap_file.open("rb") as stream:
        return sorted(make_reader(stream).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)


def middle_chunk(mcap_file: Path) -> Any:
    """A chunk with chunks with messages after it too (the last but one)."""
    return chunks(mcap_file)[-2]


def damaged_copy(source: Path, copy: Path, kind: str = "zstd") -> tuple[Path, int]:
    """A copy of the bag with one chunk damaged: its zstd frame header, or bytes in its data.

    Returns the copy and the damaged chunk's offset.
    """
    import shutil

    shutil.copytree(source, copy)
    mcap_file = next(copy.glob("*.mcap"))
    index = middle_chunk(mcap_file)
    data = bytearray(mcap_file.read_bytes())
    # Inside this chunk's compressed bytes: a recorder's last chunks can hold one message
    # (287 bytes: 1000 bytes in, the damage fell in the next chunk and the error named it).
    inside = min(1000, (index.compressed_size - 8) // 2)
    start = index.chunk_start_offset + CHUNK_DATA + (0 if kind == "zstd" else inside)
    for i in range(start, start + 8):
        data[i] ^= 0xFF
    mcap_file.write_bytes(bytes(data))
    return copy, index.chunk_start_offset


def copy_bag(source: Path, copy: Path, skipped: Any = (), keep: Any = None,
             custom_data: dict[str, str] | None = None) -> Path:
    """``source`` rewritten by our writer without the topics ``skipped``.

    ``keep(message, index)`` (index: the message's number on its topic) drops messages it
    answers False for; ``custom_data`` replaces the bag's.
    """
    from mpc_tracker.bag import BagReader, BagWriter
    from mpc_tracker.bag.serialization import definition

    with BagReader(source) as reader:
        custom = dict(reader.metadata.custom_data or {}) if custom_data is None else custom_data
        with BagWriter(copy, flush_period=None, custom_data=custom) as writer:
            names = {topic.name: writer.add_topic(topic.name, topic.message_type,
                                                  list(topic.offered_qos_profiles),
                                                  definition(topic.message_type))
                     for topic in reader.metadata.topics if topic.name not in skipped}
            counts: dict[str, int] = {}
            for message in reader.messages(list(names)):
                index = counts[message.topic] = counts.get(message.topic, -1) + 1
                if keep is None or keep(message, index):
                    writer.write(names[message.topic], message.log_time_ns, message.data)
    return copy
