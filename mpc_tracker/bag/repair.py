# SPDX-License-Identifier: Apache-2.0
"""Rebuild a complete bag from an interrupted recording.

A recorder killed with SIGKILL (or a full disk) leaves an MCAP file without summary and footer,
and no metadata.yaml. The file is scanned record by record from the start; every complete record
is kept — schemas, channels, and the messages of each chunk whose length and CRC check out. A
chunk that does not decompress or check out is skipped (its messages are counted as dropped)
and the scan goes on; it ends at a truncated record or the end of the file. The recovered
content is written as a new complete MCAP file (same file name, same topics, QoS and
timestamps), the damaged original is kept beside it with the suffix ``.orig``, and
metadata.yaml is written last.
"""

from __future__ import annotations

import os
import shutil
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Footer, Message, MessageIndex, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from mpc_tracker.bag.errors import BagError, BagExistsError
from mpc_tracker.bag.metadata import METADATA_FILE, read_metadata_file
from mpc_tracker.bag.reader import (
    MCAP_MAGIC,
    READ_ERRORS,
    BagReader,
    bag_directory,
    error_reason,
    storage_files,
)
from mpc_tracker.bag.serialization import MessageDefinition
from mpc_tracker.bag.writer import BagWriter


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk the scan skipped: where it starts, why, and how many messages it held."""

    offset: int
    reason: str
    messages: int | None  # from the message index records after it; None if there were none
    length: int = 0  # bytes of the record


@dataclass
class ScanResult:
    """What a sequential scan of an MCAP file found."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    complete: bool = False  # a footer was reached
    valid_bytes: int = 0  # length of the intact prefix
    problem: str = ""  # why the scan stopped early
    damaged: list[DamagedChunk] = field(default_factory=list)  # skipped, the scan went on


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair_bag` did."""

    directory: Path
    recovered_messages: int
    topics: dict[str, int]  # messages per topic
    dropped_bytes: int  # bytes of the damaged file not recovered (damaged records, cut-off end)
    problem: str  # what was wrong with it ("" when the bag was already complete)
    backup: Path | None  # where the damaged original was kept
    repaired: bool
    dropped_messages: int | None = 0  # messages lost with damaged chunks; None: not known
    damaged_chunks: int = 0  # chunks skipped in the middle of the file


def scan_mcap(path: Path) -> ScanResult:
    """Read every intact record of an MCAP file with mcap's stream reader (module docstring).

    Chunks are broken up here rather than by the reader, so that one whose CRC is missing
    (rosbags writes 0) or wrong, or that does not decompress, is skipped with the reason while
    the scan goes on with the next record. Where a damaged record's length itself is wrong, the
    scan resumes at the next chunk the file's summary indexes, if it has a readable one.
    """
    try:
        stream = path.open("rb")
    except OSError as error:
        raise BagError(f"cannot read {path}: {error.strerror}") from None
    with stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f"{path} is not an MCAP file")
        chunk_offsets = _summary_chunk_offsets(stream)
        result = ScanResult(valid_bytes=len(MCAP_MAGIC))
        position = 0
        while True:
            stream.seek(position)
            if _scan_from(stream, position, result):
                break
            resume = next((o for o in chunk_offsets if o > result.valid_bytes), None)
            if resume is None:
                break
            result.damaged.append(DamagedChunk(result.valid_bytes, result.problem, None,
                                               resume - result.valid_bytes))
            result.problem = ""
            result.valid_bytes = position = resume
    result.messages = [m for m in result.messages if m.channel_id in result.channels]
    return result


def _scan_from(stream: IO[bytes], position: int, result: ScanResult) -> bool:
    """Scan records from ``position`` into ``result``; False when a record breaks the framing."""
    record: object = None
    after_damaged = False
    records = StreamReader(stream, skip_magic=position > 0, emit_chunks=True).records
    try:
        for record in records:
            contents: list[object] = [record]
            if isinstance(record, Chunk):
                try:
                    if record.uncompressed_crc == 0:
                        raise ValueError("chunk without CRC cannot be verified")
                    contents = list(breakup_chunk(record, validate_crc=True))
                    after_damaged = False
                except READ_ERRORS as error:
                    result.damaged.append(DamagedChunk(
                        result.valid_bytes, error_reason(error), None,
                        stream.tell() - result.valid_bytes))
                    contents, after_damaged = [], True
            elif isinstance(record, MessageIndex):
                if after_damaged:
                    last = result.damaged[-1]
                    result.damaged[-1] = DamagedChunk(
                        last.offset, last.reason, (last.messages or 0) + len(record.records),
                        last.length)
            else:
                after_damaged = False
            for item in contents:
                if isinstance(item, Schema):
                    result.schemas[item.id] = item
                elif isinstance(item, Channel):
                    result.channels[item.id] = item
                elif isinstance(item, Message):
                    result.messages.append(item)
            result.valid_bytes = stream.tell()
        result.complete = True
    except _SCAN_ERRORS as error:
        result.problem = ("footer not followed by the closing magic"
                          if isinstance(record, Footer)
                          else _problem(stream, result.valid_bytes, error))
        return False
    return True


def _summary_chunk_offsets(stream: IO[bytes]) -> list[int]:
    """Start offsets of the chunks a readable summary indexes (none without one)."""
    from mcap.reader import make_reader

    try:
        stream.seek(0)
        summary = make_reader(stream).get_summary()
        if summary is None:
            return []
        offsets = sorted(index.chunk_start_offset for index in summary.chunk_indexes)
    except (*READ_ERRORS, AttributeError, MemoryError):
        return []
    finally:
        stream.seek(0)
    return offsets


_SCAN_ERRORS = (McapError, ValueError, struct.error, IndexError, UnicodeDecodeError, zlib.error,
                EOFError)


def _problem(stream: IO[bytes], offset: int, error: BaseException) -> str:
    """Why the scan stopped at ``offset``: the file ends there, a record is cut off, or corrupt."""
    size = stream.seek(0, os.SEEK_END)
    if offset >= size:
        return "file ends without a footer"
    stream.seek(offset)
    header = stream.read(9)
    if len(header) < 9 or offset + 9 + struct.unpack_from("<Q", header, 1)[0] > size:
        return f"truncated record at byte {offset}"
    return f"corrupt record (opcode 0x{header[0]:02x}) at byte {offset}: {error_reason(error)}"


def _bag_is_complete(directory: Path) -> bool:
    if not (directory / METADATA_FILE).is_file():
        return False
    try:
        with BagReader(directory) as reader:
            reader.verify()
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
    recorded = _recorded_metadata(directory)
    named = [directory / str(p) for p in recorded.get("relative_file_paths") or []][:1]
    if named and named[0].is_file():
        candidates = named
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
    try:
        counts = _write_recovered(staging, damaged, scan, recorded)
        damaged.rename(backup)
        (staging / damaged.name).rename(damaged)
        (staging / METADATA_FILE).replace(directory / METADATA_FILE)
        staging.rmdir()
    except OSError as error:
        raise BagError(f"cannot move the repaired bag into {directory}: {error.strerror}") from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)  # a failed repair leaves nothing behind
    recovered = len(scan.messages)
    return RepairReport(
        directory,
        recovered,
        counts,
        original_size - scan.valid_bytes + _damaged_bytes(scan),
        _describe(scan),
        backup,
        True,
        _dropped_messages(scan, recorded, recovered),
        len(scan.damaged),
    )


def _write_recovered(staging: Path, damaged: Path, scan: ScanResult,
                     recorded: dict[str, Any]) -> dict[str, int]:
    """Write the scanned content as a complete bag in ``staging``; messages per topic."""
    custom = recorded.get("custom_data")
    writer = BagWriter(staging, storage_file=damaged.name, flush_period=None,
                       custom_data=custom if isinstance(custom, dict) else None)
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
    return counts


def _damaged_bytes(scan: ScanResult) -> int:
    """Bytes of the damaged records skipped in the middle of the file."""
    return sum(chunk.length for chunk in scan.damaged)


def _describe(scan: ScanResult) -> str:
    """What was wrong with the file, in one line."""
    parts = [f"damaged chunk at byte {chunk.offset} ({chunk.reason})" for chunk in scan.damaged]
    if scan.problem:
        parts.append(scan.problem)
    if not parts and scan.complete:
        parts.append("metadata.yaml did not match the MCAP file")
    return "; ".join(parts)


def _dropped_messages(scan: ScanResult, recorded: dict[str, Any], recovered: int) -> int | None:
    """Messages lost: metadata.yaml's count if it has one, else the damaged chunks' indexes."""
    if scan.complete and all(chunk.messages is not None for chunk in scan.damaged):
        return sum(chunk.messages or 0 for chunk in scan.damaged)
    claimed = recorded.get("message_count")
    if isinstance(claimed, int) and claimed >= recovered:
        return claimed - recovered
    return None


def _recorded_metadata(directory: Path) -> dict[str, Any]:
    """What a damaged bag's metadata.yaml says, if anything (rosbags refuses a damaged bag)."""
    try:
        document = yaml.safe_load((directory / METADATA_FILE).read_text(encoding="utf-8"))
        info = document["rosbag2_bagfile_information"]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        return {}
    return info if isinstance(info, dict) else {}
