# SPDX-License-Identifier: Apache-2.0
"""Read rosbag2 MCAP bags: metadata, raw messages in log-time order, decoded messages.

rosbags' reader parses and checks metadata.yaml and the storage file; messages come from the
mcap package's reader with every chunk's CRC verified (the tests read the same bags with rosbags'
own reader and with mcap_ros2's decoder), and decode with rosbags' typestore. Every problem — a
missing path, a file that is not a bag, an interrupted recording, a truncated or corrupt MCAP
file — is a :class:`BagError` with a one-line reason.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any

import yaml
import zstandard
from mcap.exceptions import McapError
from mcap.records import Chunk, McapRecord, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk

from mpc_tracker.bag.errors import BagError, IncompleteBagError
from mpc_tracker.bag.metadata import METADATA_FILE, BagMetadata, TopicMetadata, read_metadata_file
from mpc_tracker.bag.serialization import deserialize, register_definition, typestore

if TYPE_CHECKING:
    from mcap.reader import McapReader
    from mcap.summary import Summary

MCAP_MAGIC = b"\x89MCAP0\r\n"
# What the mcap library raises for damaged files (CRC mismatches are ValueErrors, undecodable
# zstd chunks ZstdError, lz4 ones RuntimeError).
READ_ERRORS = (McapError, OSError, ValueError, KeyError, IndexError, struct.error, zlib.error,
               EOFError, UnicodeDecodeError, StopIteration, zstandard.ZstdError, RuntimeError)
_READ_ERRORS = READ_ERRORS


def read_chunk_at(stream: IO[bytes], offset: int) -> list[McapRecord]:
    """The records of the chunk starting at ``offset``, its CRC checked; raises READ_ERRORS."""
    stream.seek(offset)
    record = next(iter(StreamReader(stream, skip_magic=True, emit_chunks=True).records))
    if not isinstance(record, Chunk):
        raise ValueError(f"no chunk at byte {offset}")
    return list(breakup_chunk(record, validate_crc=True))


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: serialized CDR bytes as received."""

    topic: str
    type_name: str
    log_time_ns: int  # receive time (sim time under use_sim_time)
    data: bytes
    # The MCAP publish time: our recorder's is the publisher's send time (DDS source
    # timestamp); a writer that has none puts the log time there.
    publish_time_ns: int


def bag_directory(path: str | Path) -> Path:
    """The bag directory for ``path`` (the directory itself or its .mcap file)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path} does not exist")
    if path.is_file():
        if path.suffix == ".mcap" and (path.parent / METADATA_FILE).is_file():
            return path.parent
        raise BagError(f"{path} is not a rosbag2 bag (expected a directory with "
                       f"{METADATA_FILE} and an .mcap file)")
    return path


def storage_files(directory: Path) -> list[Path]:
    """The .mcap files in a bag directory."""
    return sorted(p for p in directory.glob("*.mcap") if p.is_file())


def check_mcap_file(path: Path) -> None:
    """Fail clearly unless ``path`` starts and ends with the MCAP magic."""
    try:
        size = path.stat().st_size
        with path.open("rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
            stream.seek(max(0, size - len(MCAP_MAGIC)))
            tail = stream.read(len(MCAP_MAGIC))
    except OSError as error:
        raise BagError(f"cannot read {path}: {error.strerror}") from None
    if head != MCAP_MAGIC:
        raise BagError(f"{path} is not an MCAP file")
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise IncompleteBagError(
            f"{path} is truncated (no MCAP footer): run `mpc-tracker bag repair {path.parent}`"
        )


class BagReader:
    """An open bag. Use as a context manager; ``messages()`` iterates in log-time order."""

    def __init__(self, path: str | Path) -> None:
        self.directory = bag_directory(path)
        if not (self.directory / METADATA_FILE).is_file() and not storage_files(self.directory):
            raise BagError(f"{self.directory} is not a rosbag2 bag (no {METADATA_FILE}, "
                           f"no .mcap file)")
        self.metadata: BagMetadata = _checked_metadata(self.directory)
        self.storage_path = self.directory / self.metadata.storage_file
        self._stream: IO[bytes] | None = None
        self._reader: McapReader | None = None
        self._summary: Summary | None = None

    # -- lifecycle --------------------------------------------------------------------------
    def open(self) -> BagReader:
        """Open the MCAP file, read its summary and check it against metadata.yaml."""
        from mcap.reader import make_reader

        try:
            self._stream = self.storage_path.open("rb")
            self._reader = make_reader(self._stream, validate_crcs=True)
            self._summary = self._reader.get_summary()
        except _READ_ERRORS as error:
            self.close()
            raise BagError(f"cannot read bag {self.directory}: {_reason(error)}") from None
        if self._summary is None:
            self.close()
            raise IncompleteBagError(f"{self.storage_path} has no summary: run "
                                     f"`mpc-tracker bag repair {self.directory}`")
        try:
            self._check_summary()
        except BagError:
            self.close()
            raise
        for schema in self._summary.schemas.values():
            if schema.name not in typestore().fielddefs and schema.data:
                try:
                    register_definition(schema.name, schema.data.decode())
                except (BagError, UnicodeDecodeError):
                    pass  # raw access still works; decoding this type will say why it fails
        return self

    def _check_summary(self) -> None:
        """metadata.yaml and the MCAP summary must describe the same topics, counts and times."""
        summary = self._summary
        assert summary is not None  # open() refuses a file without one
        channels = {channel.topic: channel for channel in summary.channels.values()}
        counts = summary.statistics.channel_message_counts if summary.statistics else None
        hint = f": `mpc-tracker bag repair {self.directory}` rewrites metadata.yaml"
        listed = {topic.name for topic in self.metadata.topics}
        unlisted = sorted(name for name, channel in channels.items()
                          if name not in listed and (counts or {}).get(channel.id, 1))
        if unlisted:
            raise BagError(f"bag {self.directory}: the MCAP file has messages on "
                           f"{', '.join(unlisted)}, metadata.yaml does not list them{hint}")
        for topic in self.metadata.topics:
            channel = channels.get(topic.name)
            schema = summary.schemas.get(channel.schema_id) if channel else None
            if channel is None or schema is None or schema.name != topic.message_type:
                raise BagError(f"bag {self.directory}: metadata.yaml lists {topic.name} "
                               f"({topic.message_type}), the MCAP file does not")
            if counts is not None and counts.get(channel.id, 0) != topic.message_count:
                raise BagError(
                    f"bag {self.directory}: metadata.yaml counts {topic.message_count} "
                    f"messages on {topic.name}, the MCAP file {counts.get(channel.id, 0)}{hint}"
                )
        if summary.statistics is not None:
            self._check_totals(summary.statistics, hint)

    def _check_totals(self, statistics: Statistics, hint: str) -> None:
        """metadata.yaml's message counts, start and duration against the MCAP statistics."""
        info = _raw_metadata(self.directory / METADATA_FILE)
        total = statistics.message_count
        claims = [("message_count", info.get("message_count"))]
        claims += [(f"files[{i}].message_count", entry.get("message_count"))
                   for i, entry in enumerate(info.get("files") or []) if isinstance(entry, dict)]
        for where, claimed in claims:
            if isinstance(claimed, int) and claimed != total:
                raise BagError(f"bag {self.directory}: metadata.yaml {where} is {claimed}, the "
                               f"MCAP file has {total} messages{hint}")
        if total:
            start = statistics.message_start_time
            duration = statistics.message_end_time - start
            if (self.metadata.starting_time_ns, self.metadata.duration_ns) != (start, duration):
                raise BagError(
                    f"bag {self.directory}: metadata.yaml starts at "
                    f"{format_ns(self.metadata.starting_time_ns)} s and lasts "
                    f"{format_ns(self.metadata.duration_ns)} s, the MCAP file's messages at "
                    f"{format_ns(start)} s for {format_ns(duration)} s{hint}"
                )

    def close(self) -> None:
        """Close the file."""
        stream, self._stream = self._stream, None
        if stream is not None:
            stream.close()
        self._reader = None

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()

    # -- content ----------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicMetadata]:
        """Topics by name, as metadata.yaml lists them."""
        return {topic.name: topic for topic in self.metadata.topics}

    def messages(self, topics: Collection[str] | None = None) -> Iterator[BagMessage]:
        """Raw messages of ``topics`` (default all) in log-time order; chunk CRCs checked."""
        if self._reader is None:
            raise BagError(f"bag {self.directory} is not open")
        wanted = set(self.topics if topics is None else topics)
        unknown = wanted - set(self.topics)
        if unknown:
            raise BagError(f"bag {self.directory} has no topic {', '.join(sorted(unknown))}")
        if not wanted:
            return
        types = {topic.name: topic.message_type for topic in self.metadata.topics}
        try:
            for _, channel, message in self._reader.iter_messages(
                topics=sorted(wanted), log_time_order=True
            ):
                yield BagMessage(channel.topic, types[channel.topic], int(message.log_time),
                                 bytes(message.data), int(message.publish_time))
        except _READ_ERRORS as error:
            self.verify()  # names the damaged chunk, if that is what failed
            raise BagError(f"cannot read bag {self.directory}: {_reason(error)}") from None

    def verify(self) -> int:
        """Decompress every chunk and check its CRC; BagError naming the first damaged one.

        Returns the number of chunks checked.
        """
        if self._summary is None:
            raise BagError(f"bag {self.directory} is not open")
        try:
            stream = self.storage_path.open("rb")
        except OSError as error:
            raise BagError(f"cannot read {self.storage_path}: {error.strerror}") from None
        indexes = sorted(self._summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
        with stream:
            for index in indexes:
                try:
                    read_chunk_at(stream, index.chunk_start_offset)
                except READ_ERRORS as error:
                    start = index.message_start_time - self.metadata.starting_time_ns
                    end = index.message_end_time - self.metadata.starting_time_ns
                    raise BagError(
                        f"cannot read bag {self.directory}: the chunk at byte "
                        f"{index.chunk_start_offset} "
                        f"(messages {start * 1e-9:.3f}..{end * 1e-9:.3f} s into the bag) is "
                        f"corrupt ({_reason(error)}): `mpc-tracker bag repair {self.directory}` "
                        "keeps the intact chunks"
                    ) from None
        return len(indexes)

    def decoded(self, topics: Collection[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """``(raw, decoded)`` pairs; decoded messages are rosbags typestore objects."""
        for message in self.messages(topics):
            yield message, deserialize(message.data, message.type_name)


def _checked_metadata(directory: Path) -> BagMetadata:
    """Metadata via rosbags; if it rejects a bag whose YAML loads, our repair hint if it fits."""
    try:
        return read_metadata_file(directory)
    except IncompleteBagError:
        raise
    except BagError:
        if _loads(directory / METADATA_FILE):  # else the metadata is the problem, as rosbags says
            for path in storage_files(directory):
                check_mcap_file(path)
        raise


def format_ns(nanoseconds: int) -> str:
    """Integer nanoseconds as exact decimal seconds (a float loses digits of epoch times)."""
    sign = "-" if nanoseconds < 0 else ""
    seconds, rest = divmod(abs(int(nanoseconds)), 1_000_000_000)
    return f"{sign}{seconds}.{rest:09d}"


def _raw_metadata(path: Path) -> dict[str, Any]:
    """metadata.yaml's ``rosbag2_bagfile_information`` as plain YAML (rosbags has checked it)."""
    try:
        info = yaml.safe_load(path.read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError):
        return {}
    return info if isinstance(info, dict) else {}


def _loads(path: Path) -> bool:
    try:
        yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False
    return True


def error_reason(error: BaseException) -> str:
    """An exception's message as one line."""
    text = str(error).strip() or type(error).__name__
    return text.splitlines()[0]


_reason = error_reason
