# SPDX-License-Identifier: Apache-2.0
"""rosbag2's metadata (metadata.yaml) and the QoS profiles of its topics, through rosbags.

rosbag2 (Jazzy) replays a topic with the QoS its publishers offered, read from
``offered_qos_profiles``. Profiles are kept here in metadata version 9's own spelling (a dict
of lower-case policy names and ``{sec, nsec}`` durations), which is what rosbags'
``dump_qos_v9`` gives; rosbags parses (``parse_qos``), writes and checks metadata.yaml.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final, cast

import yaml
from rosbags.interfaces import ConnectionExtRosbag2, Qos
from rosbags.rosbag2 import Reader, ReaderError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2.reader import DirectoryReader

from mpc_tracker.bag.errors import BagError, IncompleteBagError
from mpc_tracker.topics import QosSpec

if TYPE_CHECKING:
    from rosbags.rosbag2.metadata import QosDict

METADATA_FILE = "metadata.yaml"
METADATA_VERSION: Final = 9  # Final: rosbags' Writer takes the literal versions 8 and 9
SERIALIZATION_FORMAT = "cdr"
# rmw's RMW_DURATION_INFINITE as rosbag2 Jazzy writes it.
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}

QosProfile = dict[str, Any]  # one entry of offered_qos_profiles (version 9 spelling)


def qos_profile(
    *,
    reliable: bool = True,
    transient_local: bool = False,
    depth: int = 10,
    history: str = "keep_last",
) -> QosProfile:
    """A profile with ROS's defaults for everything but the given policies."""
    return {
        "history": history,
        "depth": int(depth),
        "reliability": "reliable" if reliable else "best_effort",
        "durability": "transient_local" if transient_local else "volatile",
        "deadline": dict(INFINITE_DURATION),
        "lifespan": dict(INFINITE_DURATION),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE_DURATION),
        "avoid_ros_namespace_conventions": False,
    }


def qos_from_spec(spec: QosSpec) -> QosProfile:
    """The profile a node offers for a topic of :mod:`mpc_tracker.topics`."""
    return qos_profile(reliable=spec.reliable, transient_local=spec.transient_local,
                       depth=spec.depth)


def parse_qos_profiles(profiles: Iterable[QosProfile] | str | None) -> list[Qos]:
    """Profiles for rosbags from metadata.yaml entries or a channel's YAML string (any version)."""
    if profiles is None:
        return []
    try:
        # Entries of any metadata version: rosbags checks their keys (the errors below).
        return parse_qos(profiles if isinstance(profiles, str)
                         else cast("list[QosDict]", list(profiles)))
    except ReaderError as error:
        raise BagError(str(error).splitlines()[0]) from None
    except (KeyError, TypeError, AttributeError) as error:
        raise BagError(f"offered_qos_profiles entry is incomplete: {error!r}") from None


def normalize_qos_profiles(profiles: Iterable[QosProfile] | str | None) -> list[QosProfile]:
    """Profiles in version 9 spelling (from integer codes of older versions, or YAML text)."""
    return [dict(p) for p in dump_qos_v9(parse_qos_profiles(profiles))]


@dataclass(frozen=True)
class TopicMetadata:
    """One topic as metadata.yaml describes it."""

    name: str
    message_type: str
    offered_qos_profiles: tuple[QosProfile, ...]
    type_description_hash: str
    message_count: int
    serialization_format: str = SERIALIZATION_FORMAT


@dataclass(frozen=True)
class BagMetadata:
    """The content of a bag's metadata.yaml."""

    storage_file: str  # the one .mcap file, relative to the bag directory
    starting_time_ns: int
    duration_ns: int
    message_count: int
    topics: tuple[TopicMetadata, ...]
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: Mapping[str, str] | None = None
    ros_distro: str = ""
    version: int = METADATA_VERSION


def metadata_of(reader: Reader) -> BagMetadata:
    """The metadata of an open rosbags reader of a bag directory with one storage file.

    rosbags reports duration as end - start + 1 ns and hides the version; both are undone here.
    """
    assert isinstance(reader.storage, DirectoryReader)  # a bag directory's reader
    storages = reader.storage.storages
    if len(storages) != 1:
        raise BagError(f"{reader.path}: expected exactly one storage file, got {len(storages)}")
    topics = []
    for connection in reader.connections:
        ext = connection.ext
        assert isinstance(ext, ConnectionExtRosbag2)
        topics.append(TopicMetadata(
            connection.topic,
            connection.msgtype,
            tuple(dict(p) for p in dump_qos_v9(ext.offered_qos_profiles)),
            connection.digest,
            connection.msgcount,
            ext.serialization_format,
        ))
    count = reader.message_count
    document = yaml.safe_load((reader.path / METADATA_FILE).read_text(encoding="utf-8"))
    custom = reader.storage.metadata.custom
    # Every rosbags storage reader (mcap, sqlite3) keeps its file's path; its Protocol omits it.
    storage_path = storages[0].path  # type: ignore[attr-defined]
    return BagMetadata(
        storage_file=Path(storage_path).name,
        starting_time_ns=reader.start_time if count else 0,
        duration_ns=reader.duration - 1 if count else 0,
        message_count=count,
        topics=tuple(topics),
        compression_format=reader.compression_format or "",
        compression_mode=reader.compression_mode or "",
        custom_data={str(k): str(v) for k, v in custom.items()} if custom else None,
        ros_distro=reader.ros_distro or "",
        version=int(document["rosbag2_bagfile_information"]["version"]),
    )


# rosbags' MCAP reader trusts the lengths in a damaged summary (MemoryError, struct errors).
_OPEN_ERRORS = (ReaderError, OSError, MemoryError, ValueError, KeyError, IndexError, EOFError,
                struct.error)


def open_rosbags(directory: Path) -> Reader:
    """An open rosbags reader of ``directory``: it checks metadata.yaml and the storage file."""
    if not (Path(directory) / METADATA_FILE).is_file():
        raise IncompleteBagError(
            f"{directory} has no {METADATA_FILE} (recording interrupted?): "
            f"run `mpc-tracker bag repair {directory}`"
        )
    reader = Reader(Path(directory))
    try:
        reader.open()
    except _OPEN_ERRORS as error:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else repr(error)
        raise BagError(f"cannot read bag {directory}: {reason}") from None
    return reader


def read_metadata_file(directory: Path) -> BagMetadata:
    """Parse and check ``directory/metadata.yaml`` (and that its storage file opens)."""
    reader = open_rosbags(directory)
    try:
        return metadata_of(reader)
    finally:
        reader.close()
