"""Bag writer: a rosbag2-style folder of ROS 2 profile MCAP files, split by size or duration.

Each file gets the header profile ``ros2``, one ``ros2msg`` schema per type, one ``cdr``
channel per topic with ``offered_qos_profiles`` and ``topic_type_hash`` metadata, a
``rosbag2`` metadata record (at open and again at close), chunks with message indexes and a
full summary. Chunks are closed by size and by age, so a killed recorder loses little.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Callable, Sequence

from mcap.writer import CompressionType, IndexType, Writer

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.metadata import (BagMetadata, FileInfo, TopicInfo, serialized_metadata,
                                          write_metadata_file)
from microdubins_ros.bag.msgdefs import MessageDefinition, message_definition
from microdubins_ros.bag.qos import QosProfile, dump_profiles
from microdubins_ros.core.units import NS_PER_S

PROFILE = "ros2"
LIBRARY = "microdubins_ros (mcap-python)"
CHUNK_SIZE = 768 * 1024          # libmcap's default, which rosbag2 keeps
CHUNK_MAX_AGE_S = 0.5            # close a chunk at least this often (crash recovery)
MESSAGE_OVERHEAD = 31            # opcode + length + channel + sequence + two times
COMPRESSION = {"none": CompressionType.NONE, "": CompressionType.NONE,
               "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


def check_new_bag_folder(folder: Path) -> None:
    """Raise BagError unless ``folder`` does not exist yet and its parent is writable."""
    folder = Path(folder)
    if folder.exists():
        raise BagError(f"output folder '{folder}' already exists; refusing to overwrite it")
    parent = folder.parent if str(folder.parent) else Path(".")
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise BagError(f"cannot create output folder '{folder}': '{probe}' is not writable")


@dataclass
class _Topic:
    info: TopicInfo
    definition: MessageDefinition


@dataclass
class _File:
    path: Path
    stream: BinaryIO
    mcap: Writer
    channels: dict[int, int] = field(default_factory=dict)   # topic id -> channel id
    schemas: dict[str, int] = field(default_factory=dict)    # type -> schema id
    info: FileInfo = field(default_factory=lambda: FileInfo(path=""))
    end_ns: int = 0
    pending_bytes: int = 0
    pending_since: float = 0.0


class BagWriter:
    """Writes one bag folder; use as a context manager or call open() and close()."""

    def __init__(self, folder: str | os.PathLike[str], *, max_bag_size: int = 0,
                 max_bag_duration_s: float = 0.0, compression: str = "none",
                 chunk_size: int = CHUNK_SIZE, chunk_max_age_s: float = CHUNK_MAX_AGE_S,
                 custom_data: dict[str, str] | None = None,
                 definition_source: Callable[[str], MessageDefinition] = message_definition,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if compression not in COMPRESSION:
            raise BagError(f"unknown compression '{compression}' (use none, zstd or lz4)")
        if max_bag_size < 0 or max_bag_duration_s < 0:
            raise BagError("max bag size and duration must be >= 0 (0 = no split)")
        self.folder = Path(folder)
        self.name = self.folder.name or "bag"
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(max_bag_duration_s * NS_PER_S)
        self.compression = compression or "none"
        self.chunk_size = int(chunk_size)
        self.chunk_max_age_s = float(chunk_max_age_s)
        self._definition_source = definition_source
        self._clock = clock
        self._topics: list[_Topic] = []
        self._topic_ids: dict[str, int] = {}
        self._files: list[FileInfo] = []
        self._file: _File | None = None
        self._split_pending = False
        self._closed = False
        self.metadata = BagMetadata(custom_data=dict(custom_data or {}))

    # ---- lifecycle ----------------------------------------------------------------------
    def open(self) -> "BagWriter":
        """Create the folder (never an existing one) and the first file."""
        check_new_bag_folder(self.folder)
        try:
            self.folder.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f"cannot create output folder '{self.folder}': {exc.strerror}") \
                from None
        self._open_file()
        return self

    def __enter__(self) -> "BagWriter":
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> BagMetadata:
        """Finish the current file (summary, final metadata) and write metadata.yaml; idempotent."""
        if not self._closed:
            self._closed = True
            self._close_file()
            write_metadata_file(self.folder, self._bag_metadata())
        return self.metadata

    @property
    def file_paths(self) -> list[Path]:
        """Storage files so far, in order."""
        return [self.folder / f.path for f in self._files] + (
            [self._file.path] if self._file else [])

    # ---- topics and messages ------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos: Sequence[QosProfile] = (),
                  type_hash: str = "", serialization_format: str = "cdr") -> int:
        """Register a topic (idempotent by name) and return its id for :meth:`write`."""
        if name in self._topic_ids:
            return self._topic_ids[name]
        topic_id = len(self._topics)
        info = TopicInfo(name=name, type=type_name, serialization_format=serialization_format,
                         offered_qos_profiles=list(offered_qos), type_description_hash=type_hash)
        self._topics.append(_Topic(info, self._definition_source(type_name)))
        self._topic_ids[name] = topic_id
        if self._file is not None:
            self._register(self._file, topic_id)
        return topic_id

    def topic_id(self, name: str) -> int | None:
        """The id of a registered topic, or None."""
        return self._topic_ids.get(name)

    def write(self, topic_id: int, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized message; splits and closes chunks as configured."""
        f = self._file
        if f is None:
            raise BagError("bag writer is not open")
        if self._split_pending or (
                self.max_bag_duration_ns and f.info.message_count
                and log_time_ns - f.info.starting_time_ns > self.max_bag_duration_ns):
            self.split()
            f = self._file
            assert f is not None
        if f.info.message_count == 0:
            f.info.starting_time_ns = log_time_ns
            f.end_ns = log_time_ns
        else:
            f.info.starting_time_ns = min(f.info.starting_time_ns, log_time_ns)
            f.end_ns = max(f.end_ns, log_time_ns)
        f.mcap.add_message(f.channels[topic_id], log_time_ns, data, publish_time_ns, 0)
        f.info.message_count += 1
        self._topics[topic_id].info.message_count += 1
        if f.pending_bytes == 0:
            f.pending_since = self._clock()
        f.pending_bytes += len(data) + MESSAGE_OVERHEAD
        if f.pending_bytes >= self.chunk_size:
            self._flush_chunk(f)
        if self.max_bag_size and self._file_size(f) >= self.max_bag_size:
            self._split_pending = True

    def flush_stale_chunk(self) -> bool:
        """Close the open chunk if it is older than the maximum chunk age; True if it did."""
        f = self._file
        if f is None or f.pending_bytes == 0:
            return False
        if self._clock() - f.pending_since < self.chunk_max_age_s:
            return False
        self._flush_chunk(f)
        return True

    def split(self) -> None:
        """Close the current file and continue in the next ``<name>_<n>.mcap``."""
        self._split_pending = False
        self._close_file()
        self._open_file()

    # ---- internals ------------------------------------------------------------------------
    def _file_size(self, f: _File) -> int:
        return f.stream.tell() + f.pending_bytes

    def _flush_chunk(self, f: _File) -> None:
        f.mcap.flush()
        f.pending_bytes = 0

    def _open_file(self) -> None:
        index = len(self._files)
        path = self.folder / f"{self.name}_{index}.mcap"
        try:
            stream = open(path, "xb")
        except OSError as exc:
            raise BagError(f"cannot create '{path}': {exc.strerror}") from None
        writer = Writer(stream, chunk_size=1 << 62, compression=COMPRESSION[self.compression],
                        index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                        use_chunking=True, use_statistics=True, use_summary_offsets=True,
                        enable_crcs=True)
        writer.start(profile=PROFILE, library=LIBRARY)
        f = _File(path=path, stream=stream, mcap=writer, info=FileInfo(path=path.name))
        self._file = f
        writer.add_metadata("rosbag2", {"serialized_metadata":
                                        serialized_metadata(self._bag_metadata())})
        for topic_id in range(len(self._topics)):
            self._register(f, topic_id)
        stream.flush()

    def _register(self, f: _File, topic_id: int) -> None:
        topic = self._topics[topic_id]
        definition = topic.definition
        schema_id = f.schemas.get(topic.info.type)
        if schema_id is None:
            schema_id = f.mcap.register_schema(topic.info.type, definition.encoding,
                                               definition.text.encode("utf-8"))
            f.schemas[topic.info.type] = schema_id
        f.channels[topic_id] = f.mcap.register_channel(
            topic.info.name, topic.info.serialization_format, schema_id,
            {"offered_qos_profiles": dump_profiles(topic.info.offered_qos_profiles),
             "topic_type_hash": topic.info.type_description_hash})

    def _close_file(self) -> None:
        f = self._file
        if f is None:
            return
        self._file = None
        f.info.duration_ns = f.end_ns - f.info.starting_time_ns if f.info.message_count else 0
        self._files.append(f.info)
        try:
            f.mcap.add_metadata("rosbag2", {"serialized_metadata":
                                            serialized_metadata(self._bag_metadata())})
            f.mcap.finish()
        finally:
            f.stream.close()

    def _bag_metadata(self) -> BagMetadata:
        files = list(self._files)
        if self._file is not None:
            cur = self._file
            cur.info.duration_ns = cur.end_ns - cur.info.starting_time_ns \
                if cur.info.message_count else 0
            files.append(cur.info)
        meta = self.metadata
        meta.files = files
        meta.topics = [t.info for t in self._topics]
        meta.message_count = sum(f.message_count for f in files)
        meta.compression_format = ""   # chunk compression lives inside MCAP, as rosbag2's
        meta.compression_mode = ""     # storage-config 'compression' option does
        used = [f for f in files if f.message_count]
        if used:
            start = min(f.starting_time_ns for f in used)
            end = max(f.starting_time_ns + f.duration_ns for f in used)
            meta.starting_time_ns, meta.duration_ns = start, end - start
        return meta
