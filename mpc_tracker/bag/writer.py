# SPDX-License-Identifier: Apache-2.0
"""Write rosbag2 bags: a directory with one MCAP file (profile ros2) and metadata.yaml.

rosbags' ``Writer`` (version 9, MCAP) keeps the topics, counts and times, dumps the QoS and
writes metadata.yaml and the ``rosbag2`` metadata record. Its MCAP storage is replaced by
:class:`McapStorage` on the mcap package's writer, because rosbags' own (checked in 0.11.9)
writes chunks without CRCs, only when 1 MiB is full and never flushes them, drops publish time
and sequence, and omits the channels' ``topic_type_hash``.

Chunks are written out when full and at least every ``flush_period`` seconds of wall time, so a
killed recorder leaves a file readable up to its last flushed chunk (see :mod:`.repair`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from types import TracebackType

from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from rosbags.interfaces import Connection, ConnectionExtRosbag2
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9

from mpc_tracker import __version__
from mpc_tracker.bag.errors import BagError, BagExistsError
from mpc_tracker.bag.metadata import (
    METADATA_FILE,
    METADATA_VERSION,
    BagMetadata,
    QosProfile,
    TopicMetadata,
    parse_qos_profiles,
    read_metadata_file,
)
from mpc_tracker.bag.serialization import (
    MessageDefinition,
    definition,
    register_definition,
    typestore,
)

PROFILE = "ros2"
LIBRARY = f"mpc_tracker-{__version__}"
COMPRESSIONS = {"none": CompressionMode.NONE, "zstd": CompressionMode.STORAGE}
DEFAULT_CHUNK_SIZE = 1 << 20  # bytes of uncompressed chunk data
DEFAULT_FLUSH_PERIOD = 0.5  # s of wall time between chunk flushes at the latest


def storage_file_name(bag: Path) -> str:
    """The MCAP file name rosbag2 gives the first file of bag ``bag``."""
    return f"{bag.name}_0.mcap"


class McapStorage:
    """rosbags' storage-writer protocol on mcap's writer: CRCs, flushes, publish times, fsync."""

    def __init__(self, path: Path, compression: CompressionMode, *, file_name: str,
                 chunk_size: int) -> None:
        self.path = path / file_name
        self._stream = self.path.open("xb")
        self._mcap = McapWriter(
            self._stream,
            chunk_size=chunk_size,
            compression=(CompressionType.ZSTD if compression == CompressionMode.STORAGE
                         else CompressionType.NONE),
            enable_crcs=True,
        )
        self._mcap.start(profile=PROFILE, library=LIBRARY)
        self._stream.flush()
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}
        self.publish_time: int | None = None  # of the next message; rosbags passes only one time
        self.sequence = 0

    def add_msgtype(self, connection: Connection) -> None:
        """Register the schema of a type (once per type, as rosbags calls it)."""
        self._schemas[connection.msgtype] = self._mcap.register_schema(
            name=connection.msgtype,
            encoding="ros2idl" if connection.msgdef.data.startswith("=" * 80 + "\nIDL: ")
            else "ros2msg",
            data=connection.msgdef.data.encode(),
        )

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        """Register a channel with the metadata rosbag2 Jazzy reads from MCAP channels."""
        self._channels[connection.id] = self._mcap.register_channel(
            topic=connection.topic,
            message_encoding=_rosbag2_ext(connection).serialization_format,
            schema_id=self._schemas[connection.msgtype],
            metadata={"offered_qos_profiles": offered_qos_profiles,
                      "topic_type_hash": connection.digest},
        )

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        """Append one message; publish time and sequence are the ones set just before."""
        publish_time, self.publish_time = self.publish_time, None
        self._mcap.add_message(
            channel_id=self._channels[connection.id],
            log_time=timestamp,
            data=bytes(data),
            publish_time=timestamp if publish_time is None else publish_time,
            sequence=self.sequence & 0xFFFFFFFF,
        )

    def flush(self) -> None:
        """Write the open chunk and hand it to the operating system."""
        self._mcap.flush()

    def close(self, version: int, metadata: str) -> None:
        """Finish the file with rosbags' serialized metadata record, summary and footer; sync."""
        self._mcap.flush()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._mcap.finish()
        self._stream.flush()
        os.fsync(self._stream.fileno())
        self._stream.close()

    def abort(self) -> None:
        """Close without a summary; what was flushed stays readable by repair."""
        self._stream.close()


def _rosbag2_ext(connection: Connection) -> ConnectionExtRosbag2:
    """The rosbag2 part of a connection (rosbags' rosbag2 Writer makes no other kind)."""
    ext = connection.ext
    assert isinstance(ext, ConnectionExtRosbag2)
    return ext


def use_storage(bag: Writer, make_storage: Callable[[Path, CompressionMode], McapStorage]
                ) -> None:
    """Have ``bag`` open its MCAP file through ``make_storage(path, compression)``.

    rosbags' Writer takes no storage instance: it builds one at open() from its
    ``STORAGE_PLUGINS`` table, with its own file name and chunk size. This instance's table
    is replaced, so the file is ours (name, chunk size, time-based flushing). Checked against
    rosbags 0.11.9; test_bag_writer_storage.py fails if a later rosbags drops the table.
    """
    plugins = getattr(type(bag), "STORAGE_PLUGINS", None)
    if not isinstance(plugins, dict) or StoragePlugin.MCAP not in plugins:
        raise BagError("rosbags' Writer.STORAGE_PLUGINS is gone: this rosbags is newer than "
                       "0.11 and mpc_tracker's bag writer needs updating")
    # rosbags' table holds storage classes; it only calls the entry as (path, compression).
    bag.STORAGE_PLUGINS = {StoragePlugin.MCAP: make_storage}  # type: ignore[dict-item]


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
        self._bag: Writer | None = None
        self._storage: McapStorage | None = None
        self._topics: dict[str, Connection] = {}
        self._unflushed = 0
        self._last_flush = time.monotonic()
        self._closed = False

    # -- lifecycle --------------------------------------------------------------------------
    def _make_storage(self, path: Path, compression: CompressionMode) -> McapStorage:
        self._storage = McapStorage(path, compression, file_name=self.storage_file,
                                    chunk_size=self.chunk_size)
        return self._storage

    def open(self) -> BagWriter:
        """Create the bag directory and the MCAP file; never touches an existing path."""
        if self.path.exists() or self.path.is_symlink():
            raise BagExistsError(f"{self.path} exists already; bags are never overwritten")
        try:
            bag = Writer(self.path, version=METADATA_VERSION, storage_plugin=StoragePlugin.MCAP)
        except WriterError as error:
            raise BagError(str(error)) from None
        use_storage(bag, self._make_storage)
        bag.set_compression(COMPRESSIONS[self.compression], CompressionFormat.ZSTD)
        for key, value in self.custom_data.items():
            bag.set_custom_data(key, value)
        try:
            bag.open()
        except WriterError:
            raise BagExistsError(
                f"{self.path} exists already; bags are never overwritten") from None
        except OSError as error:
            if not self.path.is_dir():
                raise BagError(f"cannot create bag directory {self.path}: "
                               f"{error.strerror or error}") from None
            raise self._failure(error) from None
        self._bag = bag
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
        return self._bag is not None and not self._closed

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
        bag = self._require_open()
        if name in self._topics:
            raise BagError(f"topic {name} was added twice")
        if message_definition is None:
            message_definition = definition(type_name)
        profiles = parse_qos_profiles(offered_qos_profiles)
        type_hash = type_hash or message_definition.type_hash or _hash_of(message_definition)
        try:
            self._topics[name] = bag.add_connection(
                name, type_name, msgdef=message_definition.text, rihs01=type_hash,
                offered_qos_profiles=profiles,
            )
        except WriterError as error:
            raise BagError(str(error)) from None
        except OSError as error:
            raise self._failure(error) from None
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
        bag = self._require_open()
        connection = self._topics.get(topic)
        if connection is None:
            raise BagError(f"topic {topic} was not added to the bag")
        log_time_ns = int(log_time_ns)
        if log_time_ns < 0:
            raise BagError(f"negative log time {log_time_ns} ns on {topic}")
        assert self._storage is not None
        self._storage.publish_time = None if publish_time_ns is None else int(publish_time_ns)
        self._storage.sequence = int(sequence)
        try:
            bag.write(connection, log_time_ns, bytes(data))
        except OSError as error:
            raise self._failure(error) from None
        self._unflushed += 1
        self.flush_if_due()

    # -- durability -------------------------------------------------------------------------
    def flush(self) -> None:
        """Write the open chunk and hand everything to the operating system."""
        self._require_open()
        assert self._storage is not None
        try:
            self._storage.flush()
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
        return sum(self._bag.counts.values()) if self._bag is not None else 0

    def metadata(self) -> BagMetadata:
        """What metadata.yaml will say, from rosbags' writer's counts and times so far."""
        bag = self._require_open()
        count = sum(bag.counts.values())
        start = bag.min_timestamp if count else 0
        return BagMetadata(
            storage_file=self.storage_file,
            starting_time_ns=start,
            duration_ns=bag.max_timestamp - start if count else 0,
            message_count=count,
            topics=tuple(
                TopicMetadata(c.topic, c.msgtype,
                              tuple(dict(p)
                                    for p in dump_qos_v9(_rosbag2_ext(c).offered_qos_profiles)),
                              c.digest, bag.counts[c.id])
                for c in bag.connections
            ),
            custom_data=dict(bag.custom_data) or None,
            ros_distro="rosbags",
        )

    def close(self) -> BagMetadata:
        """Finish the MCAP file (summary, footer), sync it and write metadata.yaml."""
        bag = self._require_open()
        try:
            bag.close()
            self._closed = True
            _fsync(self.path / METADATA_FILE)
            _fsync(self.path)
        except OSError as error:
            raise self._failure(error) from None
        return read_metadata_file(self.path)

    def abort(self) -> None:
        """Stop writing; the file keeps what was flushed (``bag repair`` completes it)."""
        if self._closed:
            return
        self._closed = True
        if self._bag is not None:
            try:
                self._bag.abort()
            except OSError:
                pass  # the bag is being abandoned; the reason was reported already

    # -- helpers ----------------------------------------------------------------------------
    def _require_open(self) -> Writer:
        if self._bag is None or self._closed:
            raise BagError(f"bag {self.path} is not open for writing")
        return self._bag

    def _failure(self, error: OSError) -> BagError:
        self.abort()
        return BagError(f"cannot write bag {self.path}: {error.strerror or error}")


def _hash_of(message_definition: MessageDefinition) -> str:
    """RIHS01 hash of a type known only from a schema's text (e.g. a bag being repaired)."""
    register_definition(message_definition.type_name, message_definition.text)
    try:
        return str(typestore().hash_rihs01(message_definition.type_name))
    except Exception as error:  # rosbags raises several kinds for a broken type graph
        raise BagError(f"cannot hash {message_definition.type_name}: {error}") from None


def _fsync(path: Path) -> None:
    """Sync a file or directory: rosbags renames metadata.yaml into place without a sync."""
    descriptor = os.open(path, os.O_RDONLY)
    try:
        os.fsync(descriptor)
    finally:
        os.close(descriptor)

