# SPDX-License-Identifier: Apache-2.0
"""Read rosbag2 MCAP bags: metadata, raw messages in log-time order, decoded messages.

Metadata comes from metadata.yaml (checked here); messages through rosbags' rosbag2 reader,
an implementation independent of the ``mcap`` writer that wrote them. Every problem — a missing
path, a file that is not a bag, an interrupted recording, a truncated or corrupt MCAP file — is
a :class:`BagError` with a one-line reason.
"""

from __future__ import annotations

import struct
from collections.abc import Collection, Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from mpc_tracker.bag.errors import BagError, IncompleteBagError
from mpc_tracker.bag.messages import deserialize, register_definition, typestore
from mpc_tracker.bag.metadata import (
    METADATA_FILE,
    BagMetadata,
    TopicMetadata,
    read_metadata_file,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: serialized CDR bytes as received."""

    topic: str
    type_name: str
    log_time_ns: int  # receive time (sim time under use_sim_time)
    data: bytes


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
        self.metadata: BagMetadata = read_metadata_file(self.directory)
        self.storage_path = self.directory / self.metadata.storage_file
        if not self.storage_path.is_file():
            raise BagError(f"{self.directory}: storage file {self.metadata.storage_file} "
                           f"is missing")
        check_mcap_file(self.storage_path)
        self._stack: ExitStack | None = None
        self._reader: Any = None

    # -- lifecycle --------------------------------------------------------------------------
    def open(self) -> BagReader:
        """Open the MCAP file and read its summary."""
        from rosbags.rosbag2 import Reader, ReaderError

        self._stack = ExitStack()
        try:
            reader = Reader(self.directory)
            reader.open()
        except (ReaderError, OSError, KeyError, ValueError, struct.error) as error:
            self._stack = None
            raise BagError(f"cannot read bag {self.directory}: {_reason(error)}") from None
        self._stack.callback(reader.close)
        self._reader = reader
        for connection in reader.connections:
            if connection.msgtype not in typestore().fielddefs and connection.msgdef.data:
                try:
                    register_definition(connection.msgtype, connection.msgdef.data)
                except BagError:
                    pass  # raw access still works; decoding this type will say why it fails
        return self

    def close(self) -> None:
        """Close the file."""
        stack, self._stack = self._stack, None
        if stack is not None:
            stack.close()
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
        """Raw messages of ``topics`` (default all) in log-time order."""
        from rosbags.rosbag2 import ReaderError

        if self._reader is None:
            raise BagError(f"bag {self.directory} is not open")
        wanted = set(self.topics if topics is None else topics)
        unknown = wanted - set(self.topics)
        if unknown:
            raise BagError(f"bag {self.directory} has no topic {', '.join(sorted(unknown))}")
        connections = [c for c in self._reader.connections if c.topic in wanted]
        if not connections:
            return
        try:
            for connection, timestamp, data in self._reader.messages(connections=connections):
                yield BagMessage(connection.topic, connection.msgtype, int(timestamp),
                                 bytes(data))
        except (ReaderError, OSError, KeyError, ValueError, struct.error) as error:
            raise BagError(f"cannot read bag {self.directory}: {_reason(error)}") from None

    def decoded(self, topics: Collection[str] | None = None) -> Iterator[tuple[BagMessage, Any]]:
        """``(raw, decoded)`` pairs; decoded messages are rosbags typestore objects."""
        for message in self.messages(topics):
            yield message, deserialize(message.data, message.type_name)


def _reason(error: BaseException) -> str:
    text = str(error).strip() or type(error).__name__
    return text.splitlines()[0]
