# SPDX-License-Identifier: Apache-2.0
"""rosbag2's metadata: ``metadata.yaml`` (version 9) and the QoS profiles of its topics.

rosbag2 (Jazzy) replays a topic with the QoS its publishers offered, read from
``offered_qos_profiles``: a list of profiles, each with history, depth, reliability, durability,
deadline, lifespan, liveliness, liveliness lease duration and avoid_ros_namespace_conventions.
Version 9 spells the policies as lower-case names and durations as ``{sec, nsec}``; "infinite"
is rmw's largest duration. The same list, as a YAML string, is the ``offered_qos_profiles``
entry of each MCAP channel's metadata.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from mpc_tracker.bag.errors import BagError, IncompleteBagError
from mpc_tracker.topics import QosSpec

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
STORAGE_IDENTIFIER = "mcap"
SERIALIZATION_FORMAT = "cdr"
# rmw's RMW_DURATION_INFINITE as rosbag2 Jazzy writes it.
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}

QosProfile = dict[str, Any]  # one entry of offered_qos_profiles (version 9 spelling)

_POLICY_VALUES = {
    "history": ("system_default", "keep_last", "keep_all", "unknown"),
    "reliability": ("system_default", "reliable", "best_effort", "unknown", "best_available"),
    "durability": ("system_default", "transient_local", "volatile", "unknown", "best_available"),
    "liveliness": ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
                   "best_available"),
}
_DURATIONS = ("deadline", "lifespan", "liveliness_lease_duration")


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


def normalize_qos_profiles(profiles: Any) -> list[QosProfile]:
    """Profiles from metadata.yaml or a channel's YAML string, checked and normalised.

    Accepts version 9 names and the integer codes of older versions.
    """
    if profiles in (None, ""):
        return []
    if isinstance(profiles, str):
        try:
            profiles = yaml.safe_load(profiles)
        except yaml.YAMLError as error:
            raise BagError(f"offered_qos_profiles is not valid YAML: {error}") from None
        if profiles is None:
            return []
    if not isinstance(profiles, list):
        raise BagError(f"offered_qos_profiles must be a list, got {type(profiles).__name__}")
    normalized = []
    for item in profiles:
        if not isinstance(item, Mapping):
            raise BagError(f"offered_qos_profiles entry is not a mapping: {item!r}")
        profile = qos_profile()
        for policy, names in _POLICY_VALUES.items():
            value = item.get(policy, profile[policy])
            if isinstance(value, int) and not isinstance(value, bool) and 0 <= value < len(names):
                value = names[value]
            if value not in names:
                raise BagError(f"offered_qos_profiles: unknown {policy} {value!r}")
            profile[policy] = value
        for name in _DURATIONS:
            value = item.get(name, profile[name])
            if not (isinstance(value, Mapping) and {"sec", "nsec"} <= set(value)):
                raise BagError(f"offered_qos_profiles: {name} must have sec and nsec")
            profile[name] = {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
        profile["depth"] = int(item.get("depth", 0))
        profile["avoid_ros_namespace_conventions"] = bool(
            item.get("avoid_ros_namespace_conventions", False)
        )
        normalized.append(profile)
    return normalized


def dump_qos_profiles(profiles: Iterable[QosProfile]) -> str:
    """The YAML string stored in an MCAP channel's ``offered_qos_profiles``."""
    profiles = list(profiles)
    if not profiles:
        return ""
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).strip()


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
    ros_distro: str = "jazzy"
    version: int = METADATA_VERSION

    def document(self) -> dict[str, Any]:
        """The YAML document, as rosbag2 writes it."""
        info: dict[str, Any] = {
            "version": self.version,
            "storage_identifier": STORAGE_IDENTIFIER,
            "duration": {"nanoseconds": int(self.duration_ns)},
            "starting_time": {"nanoseconds_since_epoch": int(self.starting_time_ns)},
            "message_count": int(self.message_count),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": topic.name,
                        "type": topic.message_type,
                        "serialization_format": topic.serialization_format,
                        "offered_qos_profiles": [dict(p) for p in topic.offered_qos_profiles],
                        "type_description_hash": topic.type_description_hash,
                    },
                    "message_count": int(topic.message_count),
                }
                for topic in self.topics
            ],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": [self.storage_file],
            "files": [
                {
                    "path": self.storage_file,
                    "starting_time": {"nanoseconds_since_epoch": int(self.starting_time_ns)},
                    "duration": {"nanoseconds": int(self.duration_ns)},
                    "message_count": int(self.message_count),
                }
            ],
            "custom_data": dict(self.custom_data) if self.custom_data else {},
            "ros_distro": self.ros_distro,
        }
        return {"rosbag2_bagfile_information": info}

    def serialized(self) -> str:
        """The inner document as YAML, as stored in the MCAP ``rosbag2`` metadata record."""
        return yaml.safe_dump(self.document()["rosbag2_bagfile_information"], sort_keys=False)


def write_metadata_file(directory: Path, metadata: BagMetadata) -> Path:
    """Write ``directory/metadata.yaml`` atomically (a reader never sees half a file)."""
    path = Path(directory) / METADATA_FILE
    temporary = path.with_suffix(".yaml.tmp")
    try:
        with temporary.open("w", encoding="utf-8") as stream:
            yaml.safe_dump(metadata.document(), stream, sort_keys=False)
            stream.flush()
            os.fsync(stream.fileno())
        temporary.replace(path)
    except OSError as error:
        raise BagError(f"cannot write {path}: {error.strerror}") from None
    return path


def _require(mapping: Any, key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if not isinstance(mapping, Mapping) or key not in mapping:
        raise BagError(f"{where} lacks '{key}'")
    value = mapping[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is int:
        raise BagError(f"{where}: '{key}' has the wrong type ({type(value).__name__})")
    return value


def read_metadata_file(directory: Path) -> BagMetadata:
    """Parse and check ``directory/metadata.yaml``."""
    path = Path(directory) / METADATA_FILE
    if not path.is_file():
        raise IncompleteBagError(
            f"{directory} has no {METADATA_FILE} (recording interrupted?): "
            f"run `mpc-tracker bag repair {directory}`"
        )
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise BagError(f"cannot read {path}: {error.strerror}") from None
    except (yaml.YAMLError, UnicodeDecodeError) as error:
        reason = str(error).splitlines()[0]
        raise BagError(f"{path} is not valid YAML: {reason}") from None
    where = str(path)
    info = _require(document, "rosbag2_bagfile_information", Mapping, where)
    version = _require(info, "version", int, where)
    if not 1 <= version <= METADATA_VERSION:
        raise BagError(f"{where}: unsupported rosbag2 metadata version {version}")
    storage = _require(info, "storage_identifier", str, where)
    if storage != STORAGE_IDENTIFIER:
        raise BagError(f"{where}: storage '{storage}' is not mcap")
    files = _require(info, "relative_file_paths", list, where)
    if len(files) != 1 or not isinstance(files[0], str):
        raise BagError(f"{where}: expected exactly one storage file, got {files!r}")
    topics = []
    for entry in _require(info, "topics_with_message_count", list, where):
        topic = _require(entry, "topic_metadata", Mapping, where)
        topics.append(
            TopicMetadata(
                name=_require(topic, "name", str, where),
                message_type=_require(topic, "type", str, where),
                offered_qos_profiles=tuple(
                    normalize_qos_profiles(topic.get("offered_qos_profiles"))
                ),
                type_description_hash=str(topic.get("type_description_hash", "") or ""),
                message_count=_require(entry, "message_count", int, where),
                serialization_format=_require(topic, "serialization_format", str, where),
            )
        )
    custom = info.get("custom_data") or None
    if custom is not None and not isinstance(custom, Mapping):
        raise BagError(f"{where}: custom_data must be a mapping")
    return BagMetadata(
        storage_file=files[0],
        starting_time_ns=_require(
            _require(info, "starting_time", Mapping, where), "nanoseconds_since_epoch", int, where
        ),
        duration_ns=_require(_require(info, "duration", Mapping, where), "nanoseconds", int,
                             where),
        message_count=_require(info, "message_count", int, where),
        topics=tuple(topics),
        compression_format=str(info.get("compression_format", "") or ""),
        compression_mode=str(info.get("compression_mode", "") or ""),
        custom_data={str(k): str(v) for k, v in custom.items()} if custom else None,
        ros_distro=str(info.get("ros_distro", "") or ""),
        version=version,
    )
