# SPDX-License-Identifier: Apache-2.0
"""Rebuild a complete bag from an interrupted recording.

A recorder killed with SIGKILL (or a full disk) leaves an MCAP file without summary and footer,
and no metadata.yaml. The file is scanned record by record from the start; every complete record
is kept — schemas, channels, and the messages of each chunk whose length and CRC check out —
until the first truncated or corrupt one. The recovered content is written as a new complete
MCAP file (same file name, same topics, QoS and timestamps), the damaged original is kept
beside it with the suffix ``.orig``, and metadata.yaml is written last.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Message, Schema
from mcap.stream_reader import breakup_chunk

from mpc_tracker.bag.errors import BagError, BagExistsError
from mpc_tracker.bag.messages import MessageDefinition
from mpc_tracker.bag.metadata import METADATA_FILE, read_metadata_file
from mpc_tracker.bag.reader import MCAP_MAGIC, BagReader, bag_directory, storage_files
from mpc_tracker.bag.writer import BagWriter

_RECORD_HEADER = struct.Struct("<BQ")


@dataclass
class ScanResult:
    """What a sequential scan of an MCAP file found."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    complete: bool = False  # a footer was reached
    valid_bytes: int = 0  # length of the intact prefix
    problem: str = ""  # why the scan stopped early


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair_bag` did."""

    directory: Path
    recovered_messages: int
    topics: dict[str, int]  # messages per topic
    dropped_bytes: int  # bytes after the intact prefix of the damaged file
    problem: str  # what was wrong with it ("" when the bag was already complete)
    backup: Path | None  # where the damaged original was kept
    repaired: bool


def _records(data: bytes, start: int) -> tuple[int, int, bytes] | None:
    """The record at ``start``: (opcode, end offset, body), or None if it is cut off."""
    if start + _RECORD_HEADER.size > len(data):
        return None
    opcode, length = _RECORD_HEADER.unpack_from(data, start)
    body_start = start + _RECORD_HEADER.size
    end = body_start + length
    if end > len(data):
        return None
    return opcode, end, data[body_start:end]


def scan_mcap(path: Path) -> ScanResult:
    """Read the intact prefix of an MCAP file (see the module docstring)."""
    try:
        data = path.read_bytes()
    except OSError as error:
        raise BagError(f"cannot read {path}: {error.strerror}") from None
    if not data.startswith(MCAP_MAGIC):
        raise BagError(f"{path} is not an MCAP file")
    result = ScanResult(valid_bytes=len(MCAP_MAGIC))
    offset = len(MCAP_MAGIC)
    while True:
        record = _records(data, offset)
        if record is None:
            if offset < len(data):
                result.problem = f"truncated record at byte {offset}"
            else:
                result.problem = "file ends without a footer"
            break
        opcode, end, body = record
        try:
            content = _parse(opcode, body)
        except (McapError, ValueError, struct.error, IndexError, UnicodeDecodeError,
                zlib.error) as error:
            result.problem = f"corrupt record (opcode 0x{opcode:02x}) at byte {offset}: {error}"
            break
        for item in content:
            if isinstance(item, Schema):
                result.schemas[item.id] = item
            elif isinstance(item, Channel):
                result.channels[item.id] = item
            elif isinstance(item, Message):
                result.messages.append(item)
        offset = end
        result.valid_bytes = offset
        if opcode == Opcode.FOOTER:
            result.complete = data[offset:] == MCAP_MAGIC
            if not result.complete:
                result.problem = "footer not followed by the closing magic"
            break
        if opcode == Opcode.DATA_END:
            # The summary follows; its schemas and channels repeat the data section's.
            continue
    unknown = {m.channel_id for m in result.messages} - set(result.channels)
    if unknown:
        result.messages = [m for m in result.messages if m.channel_id in result.channels]
    return result


def _parse(opcode: int, body: bytes) -> list[object]:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.SCHEMA:
        return [Schema.read(stream)]
    if opcode == Opcode.CHANNEL:
        return [Channel.read(stream)]
    if opcode == Opcode.MESSAGE:
        return [Message.read(stream, len(body))]
    if opcode == Opcode.CHUNK:
        chunk = Chunk.read(stream)
        if chunk.uncompressed_crc == 0:
            raise ValueError("chunk without CRC cannot be verified")
        return list(breakup_chunk(chunk, validate_crc=True))
    if opcode == Opcode.FOOTER:
        return [Footer.read(stream)]
    return []  # indexes, statistics, metadata, attachments: rebuilt or not needed


def _bag_is_complete(directory: Path) -> bool:
    if not (directory / METADATA_FILE).is_file():
        return False
    try:
        with BagReader(directory) as reader:
            counted = sum(1 for _ in reader.messages())
            return counted == reader.metadata.message_count
    except BagError:
        return False


def repair_bag(path: str | Path) -> RepairReport:
    """Make the bag at ``path`` complete and valid again; the damaged file is kept."""
    directory = bag_directory(path)
    if not directory.is_dir():
        raise BagError(f"{directory} is not a bag directory")
    if _bag_is_complete(directory):
        return RepairReport(directory, read_metadata_file(directory).message_count, {}, 0, "",
                            None, False)
    candidates = storage_files(directory)
    if (directory / METADATA_FILE).is_file():
        try:
            named = directory / read_metadata_file(directory).storage_file
            candidates = [named] if named.is_file() else candidates
        except BagError:
            pass
    if len(candidates) != 1:
        found = ", ".join(p.name for p in candidates) or "none"
        raise BagError(f"{directory}: expected one .mcap file to repair, found {found}")
    damaged = candidates[0]
    backup = damaged.with_name(damaged.name + ".orig")
    if backup.exists():
        raise BagExistsError(f"{backup} exists already (an earlier repair?); not overwriting")
    scan = scan_mcap(damaged)
    if not scan.channels:
        raise BagError(f"{damaged}: nothing to recover ({scan.problem or 'no channels'})")

    original_size = damaged.stat().st_size
    staging = directory.with_name(f".{directory.name}.repair-{os.getpid()}")
    writer = BagWriter(staging, storage_file=damaged.name, flush_period=None,
                       custom_data=_custom_data(directory))
    topics: dict[int, str] = {}
    with writer:
        for channel_id, channel in sorted(scan.channels.items()):
            schema = scan.schemas.get(channel.schema_id)
            if schema is None:
                raise BagError(f"{damaged}: channel {channel.topic} has no schema")
            topics[channel_id] = writer.add_topic(
                channel.topic,
                schema.name,
                channel.metadata.get("offered_qos_profiles", ""),
                MessageDefinition(schema.name, schema.data.decode(), ""),
                type_hash=channel.metadata.get("topic_type_hash", ""),
            )
        for message in scan.messages:
            writer.write(topics[message.channel_id], message.log_time, message.data,
                         message.publish_time, message.sequence)
        counts = {topics[cid]: 0 for cid in topics}
        for message in scan.messages:
            counts[topics[message.channel_id]] += 1
    try:
        damaged.rename(backup)
        (staging / damaged.name).rename(damaged)
        (staging / METADATA_FILE).replace(directory / METADATA_FILE)
        staging.rmdir()
    except OSError as error:
        raise BagError(f"cannot move the repaired bag into {directory}: {error.strerror}") from None
    return RepairReport(
        directory,
        len(scan.messages),
        counts,
        original_size - scan.valid_bytes,
        scan.problem,
        backup,
        True,
    )


def _custom_data(directory: Path) -> dict[str, str]:
    try:
        return dict(read_metadata_file(directory).custom_data or {})
    except BagError:
        return {}
