# SPDX-License-Identifier: Apache-2.0
"""Write rosbag2 bags: a directory with one MCAP file (profile ros2) and metadata.yaml.

Messages are serialized CDR bytes, written as given. The MCAP file has schemas (``ros2msg``),
channels with ``offered_qos_profiles`` and ``topic_type_hash``, chunks with CRCs and message
indexes, and on :meth:`BagWriter.close` the summary (schemas, channels, statistics, chunk and
metadata indexes, summary offsets), the ``rosbag2`` metadata record and metadata.yaml.

Chunks are written out when full and at least every ``flush_period`` seconds of wall time, so a
killed recorder leaves a file readable up to its last flushed chunk (see :mod:`.repair`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from mpc_tracker import __version__
from mpc_tracker.bag.errors import BagError, BagExistsError
from mpc_tracker.bag.messages import MessageDefinition, definition
from mpc_tracker.bag.metadata import (
    SERIALIZATION_FORMAT,
    BagMetadata,
    QosProfile,
    TopicMetadata,
    dump_qos_profiles,
    normalize_qos_profiles,
    write_metadata_file,
)

PROFILE = "ros2"
LIBRARY = f"mpc_tracker-{__version__}"
COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD}
DEFAULT_CHUNK_SIZE = 1 << 20  # bytes of uncompressed chunk data
DEFAULT_FLUSH_PERIOD = 0.5  # s of wall time between chunk flushes at the latest


@dataclass
class _Topic:
    metadata: TopicMetadata
    channel_id: int
    count: int = 0


def storage_file_name(bag: Path) -> str:
    """The MCAP file name rosbag2 gives the first file of bag ``bag``."""
    return f"{bag.name}_0.mcap"


class BagWriter:
    """Writes one new bag at ``path`` (a directory that must not exist yet).

    Use as a context manager, or call :meth:`open` and :meth:`close`. Every failure is a
    :class:`BagError` with the reason (an existing path, an unwritable directory, a full disk).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        compression: str = "none",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_period: float | None = DEFAULT_FLUSH_PERIOD,
        custom_data: Mapping[str, str] | None = None,
        storage_file: str | None = None,
    ) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {', '.join(COMPRESSIONS)}, "
                           f"got {compression!r}")
        self.path = Path(path)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_period = flush_period
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self.storage_file = storage_file or storage_file_name(self.path)
        self._stream: IO[bytes] | None = None
        self._mcap: McapWriter | None = None
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._unflushed = 0
        self._last_flush = time.monotonic()
        self._closed = False

    # -- lifecycle --------------------------------------------------------------------------
    def open(self) -> BagWriter:
        """Create the bag directory and the MCAP file; never touches an existing path."""
        if self.path.exists() or self.path.is_symlink():
            raise BagExistsError(f"{self.path} exists already; bags are never overwritten")
        try:
            if not self.path.parent.is_dir():
                self.path.parent.mkdir(parents=True)
            self.path.mkdir()
        except FileExistsError:
            if self.path.exists():
                raise BagExistsError(
                    f"{self.path} exists already; bags are never overwritten"
                ) from None
            raise BagError(f"cannot create bag directory {self.path}: Not a directory"
                           ) from None
        except OSError as error:
            raise BagError(f"cannot create bag directory {self.path}: {error.strerror}") from None
        try:
            self._stream = (self.path / self.storage_file).open("xb")
            self._mcap = McapWriter(
                self._stream,
                chunk_size=self.chunk_size,
                compression=COMPRESSIONS[self.compression],
                enable_crcs=True,
            )
            self._mcap.start(profile=PROFILE, library=LIBRARY)
            self._stream.flush()
        except OSError as error:
            raise self._failure(error) from None
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`/:meth:`abort`."""
        return self._mcap is not None and not self._closed

    # -- content ----------------------------------------------------------------------------
    def add_topic(
        self,
        name: str,
        type_name: str,
        offered_qos_profiles: Iterable[QosProfile] | str = (),
        message_definition: MessageDefinition | None = None,
        type_hash: str | None = None,
    ) -> str:
        """Declare a topic (absolute name); returns the name to pass to :meth:`write`."""
        mcap = self._require_open()
        if name in self._topics:
            raise BagError(f"topic {name} was added twice")
        if message_definition is None:
            message_definition = definition(type_name)
        if not isinstance(offered_qos_profiles, str):
            offered_qos_profiles = list(offered_qos_profiles)
        profiles = tuple(normalize_qos_profiles(offered_qos_profiles))
        type_hash = type_hash or message_definition.type_hash
        try:
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                schema_id = mcap.register_schema(
                    name=type_name,
                    encoding=message_definition.encoding,
                    data=message_definition.text.encode(),
                )
                self._schemas[type_name] = schema_id
            channel_id = mcap.register_channel(
                topic=name,
                message_encoding=SERIALIZATION_FORMAT,
                schema_id=schema_id,
                metadata={
                    "offered_qos_profiles": dump_qos_profiles(profiles),
                    "topic_type_hash": type_hash,
                },
            )
        except OSError as error:
            raise self._failure(error) from None
        self._topics[name] = _Topic(
            TopicMetadata(name, type_name, profiles, type_hash, 0), channel_id
        )
        return name

    def has_topic(self, name: str) -> bool:
        """Whether ``name`` was added."""
        return name in self._topics

    def write(
        self,
        topic: str,
        log_time_ns: int,
        data: bytes | bytearray | memoryview,
        publish_time_ns: int | None = None,
        sequence: int = 0,
    ) -> None:
        """Append one serialized message of ``topic`` received at ``log_time_ns``."""
        mcap = self._require_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic} was not added to the bag")
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise BagError(f"negative log time {log_time_ns} ns on {topic}")
        try:
            mcap.add_message(
                channel_id=entry.channel_id,
                log_time=log_time_ns,
                data=bytes(data),
                publish_time=log_time_ns if publish_time_ns is None else int(publish_time_ns),
                sequence=int(sequence) & 0xFFFFFFFF,
            )
        except OSError as error:
            raise self._failure(error) from None
        entry.count += 1
        self._unflushed += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns,
                                                                        log_time_ns)
        self._end_ns = log_time_ns if self._end_ns is None else max(self._end_ns, log_time_ns)
        self.flush_if_due()

    # -- durability -------------------------------------------------------------------------
    def flush(self) -> None:
        """Write the open chunk and hand everything to the operating system."""
        mcap = self._require_open()
        try:
            mcap.flush()
        except OSError as error:
            raise self._failure(error) from None
        self._unflushed = 0
        self._last_flush = time.monotonic()

    def flush_if_due(self) -> None:
        """Flush when messages have waited ``flush_period`` seconds (wall time) or longer."""
        if self.flush_period is None or not self._unflushed:
            return
        if time.monotonic() - self._last_flush >= self.flush_period:
            self.flush()

    @property
    def unflushed_messages(self) -> int:
        """Messages not yet written to the file (in the open chunk)."""
        return self._unflushed

    # -- summary ----------------------------------------------------------------------------
    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(entry.count for entry in self._topics.values())

    def metadata(self) -> BagMetadata:
        """metadata.yaml for what was written so far."""
        start = self._start_ns or 0
        return BagMetadata(
            storage_file=self.storage_file,
            starting_time_ns=start,
            duration_ns=(self._end_ns or start) - start,
            message_count=self.message_count,
            topics=tuple(
                TopicMetadata(
                    entry.metadata.name,
                    entry.metadata.message_type,
                    entry.metadata.offered_qos_profiles,
                    entry.metadata.type_description_hash,
                    entry.count,
                )
                for entry in self._topics.values()
            ),
            custom_data=self.custom_data or None,
        )

    def close(self) -> BagMetadata:
        """Finish the MCAP file (summary, footer), sync it and write metadata.yaml."""
        mcap = self._require_open()
        metadata = self.metadata()
        try:
            mcap.flush()
            mcap.add_metadata("rosbag2", {"serialized_metadata": metadata.serialized()})
            mcap.finish()
            assert self._stream is not None
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
        except OSError as error:
            raise self._failure(error) from None
        self._closed = True
        write_metadata_file(self.path, metadata)
        return metadata

    def abort(self) -> None:
        """Stop writing; the file keeps what was flushed (``bag repair`` completes it)."""
        if self._closed:
            return
        self._closed = True
        if self._stream is not None:
            try:
                self._stream.close()
            except OSError:
                pass  # the bag is being abandoned; the reason was reported already

    # -- helpers ----------------------------------------------------------------------------
    def _require_open(self) -> McapWriter:
        if self._mcap is None or self._closed:
            raise BagError(f"bag {self.path} is not open for writing")
        return self._mcap

    def _failure(self, error: OSError) -> BagError:
        self.abort()
        return BagError(f"cannot write bag {self.path}: {error.strerror or error}")
