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
