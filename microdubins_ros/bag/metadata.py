"""rosbag2 ``metadata.yaml`` (format version 9): the model, its YAML text, and parsing.

The same YAML (without the ``rosbag2_bagfile_information`` root) is stored in each MCAP
file's ``rosbag2`` metadata record as ``serialized_metadata``, as rosbag2_storage_mcap does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

import yaml

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.qos import QosProfile, parse_profiles
from microdubins_ros.core.yaml_file import load_yaml_text

VERSION = 9
STORAGE_ID = "mcap"
ROS_DISTRO = "jazzy"
METADATA_FILE = "metadata.yaml"
ROOT_KEY = "rosbag2_bagfile_information"


class _Quoted(str):
    """A free-text string (custom_data) that is always written double-quoted."""


# custom_data is user text: quoted, or YAML 1.2 readers (rosbags) read 1e3 or 0o17 as numbers
yaml.SafeDumper.add_representer(
    _Quoted, lambda dumper, text: dumper.represent_scalar("tag:yaml.org,2002:str", text, style='"'))


@dataclass
class TopicInfo:
    """One topic: name, type, serialization format, offered QoS, type hash, message count."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0


@dataclass
class FileInfo:
    """One storage file of the bag, relative path plus its time range and count."""

    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


@dataclass
class BagMetadata:
    """The content of ``metadata.yaml`` (``rosbag2_storage::BagMetadata``)."""

    topics: list[TopicInfo] = field(default_factory=list)
    files: list[FileInfo] = field(default_factory=list)
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO
    storage_identifier: str = STORAGE_ID
    version: int = VERSION

    def to_node(self) -> dict[str, Any]:
        """The YAML mapping in rosbag2's key order."""
        return {
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": self.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": t.name, "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": [p.to_dict() for p in t.offered_qos_profiles],
                    "type_description_hash": t.type_description_hash},
                 "message_count": t.message_count} for t in self.topics],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": [f.path for f in self.files],
            "files": [{"path": f.path,
                       "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                       "duration": {"nanoseconds": f.duration_ns},
                       "message_count": f.message_count} for f in self.files],
            "custom_data": {_Quoted(k): _Quoted(v) for k, v in self.custom_data.items()} or None,
            "ros_distro": self.ros_distro,
        }


def _yaml_text(node: dict[str, Any]) -> str:
    """Block-style YAML in the mapping's (rosbag2's) key order; long values unfolded, as yaml-cpp."""
    return yaml.safe_dump(node, sort_keys=False, allow_unicode=True, width=math.inf)


def serialized_metadata(meta: BagMetadata) -> str:
    """The ``serialized_metadata`` value of the MCAP ``rosbag2`` metadata record."""
    return _yaml_text(meta.to_node())


def metadata_file_text(meta: BagMetadata) -> str:
    """The full ``metadata.yaml`` text."""
    return _yaml_text({ROOT_KEY: meta.to_node()})


def write_metadata_file(folder: Path, meta: BagMetadata) -> None:
    """Write ``metadata.yaml`` atomically (temp file + rename) so a crash never leaves half."""
    target = Path(folder) / METADATA_FILE
    tmp = target.with_suffix(".yaml.tmp")
    tmp.write_text(metadata_file_text(meta), encoding="utf-8")
    tmp.replace(target)


def _ns(node: Any, key: str) -> int:
    return int((node or {}).get(key, 0) or 0)


def metadata_from_node(node: dict[str, Any]) -> BagMetadata:
    """Parse a BagMetadata mapping (any version rosbag2 writes, 4..9)."""
    topics = []
    for entry in node.get("topics_with_message_count") or []:
        tm = entry.get("topic_metadata") or {}
        topics.append(TopicInfo(
            name=str(tm["name"]), type=str(tm["type"]),
            serialization_format=str(tm.get("serialization_format", "cdr")),
            offered_qos_profiles=parse_profiles(tm.get("offered_qos_profiles", [])),
            type_description_hash=str(tm.get("type_description_hash") or ""),
            message_count=int(entry.get("message_count", 0))))
    files = [FileInfo(path=str(f["path"]),
                      starting_time_ns=_ns(f.get("starting_time"), "nanoseconds_since_epoch"),
                      duration_ns=_ns(f.get("duration"), "nanoseconds"),
                      message_count=int(f.get("message_count", 0)))
             for f in node.get("files") or []]
    if not files:
        files = [FileInfo(path=str(p)) for p in node.get("relative_file_paths") or []]
    return BagMetadata(
        topics=topics, files=files,
        starting_time_ns=_ns(node.get("starting_time"), "nanoseconds_since_epoch"),
        duration_ns=_ns(node.get("duration"), "nanoseconds"),
        message_count=int(node.get("message_count", 0)),
        compression_format=str(node.get("compression_format") or ""),
        compression_mode=str(node.get("compression_mode") or ""),
        custom_data={str(k): str(v) for k, v in (node.get("custom_data") or {}).items()},
        ros_distro=str(node.get("ros_distro") or ""),
        storage_identifier=str(node.get("storage_identifier", STORAGE_ID)),
        version=int(node.get("version", VERSION)))


def file_in_bag(folder: Path, name: str, named_by: str = METADATA_FILE) -> Path:
    """``folder / name`` for a file a bag names; BagError (one line) unless it lies inside the
    folder: a relative path without ``..`` that, symlinks followed, stays in the folder (a
    crafted bag must not make ``bag info`` or ``reindex`` read or rewrite ``/etc/passwd``)."""
    relative = PurePosixPath(name)
    path = Path(folder) / relative
    inside = bool(name) and not relative.is_absolute() and ".." not in relative.parts
    if inside:
        try:
            inside = path.resolve().is_relative_to(Path(folder).resolve())
        except (OSError, RuntimeError):    # a symlink loop
            inside = False
    if not inside:
        raise BagError(f"{Path(folder) / named_by}: file '{name}' is outside the bag folder; "
                       "refusing to read it")
    return path


def _named_files(node: Any) -> list[str]:
    """Every file path a metadata mapping names (``relative_file_paths`` and ``files[].path``)."""
    names = [str(p) for p in node.get("relative_file_paths") or []]
    return names + [str(f["path"]) for f in node.get("files") or []]


def read_metadata_file(folder: Path) -> BagMetadata:
    """Read a bag folder's ``metadata.yaml``; BagError (one line) if missing or malformed, or if
    it names a file outside the folder (:func:`file_in_bag`)."""
    path = Path(folder) / METADATA_FILE
    try:
        node = load_yaml_text(path.read_text(encoding="utf-8"))[ROOT_KEY]  # (no aliases: a bag may be hostile)
        names = _named_files(node)
        meta = metadata_from_node(node)
    except FileNotFoundError:
        raise BagError(f"{folder}: no {METADATA_FILE}") from None
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise BagError(f"{path}: malformed metadata ({type(exc).__name__})") from None
    for name in names:
        file_in_bag(folder, name)
    return meta
