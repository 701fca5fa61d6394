"""Bag reader: a rosbag2 bag folder or a bare ``.mcap`` / ``.db3`` file, messages in log-time order.

Reads what this stack writes, what rosbag2_storage_mcap writes and rosbag2's sqlite3 storage
(``.db3``, :mod:`microdubins_ros.bag.sqlite_reader`). Any file that is missing, truncated or not
such a file raises :class:`BagError` with a one-line reason.
"""
from __future__ import annotations

import functools
import heapq
import re
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.reader import SeekingReader, make_reader
from mcap.records import Channel, Schema
from mcap.stream_reader import StreamReader

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.metadata import METADATA_FILE, BagMetadata, file_in_bag, read_metadata_file
from microdubins_ros.bag.msgdefs import definition_type, message_definition
from microdubins_ros.bag.qos import QosProfile, parse_profiles
from microdubins_ros.bag.sqlite_reader import Db3File

MAGIC = b"\x89MCAP0\r\n"
_INDEX = re.compile(r"_(\d+)\.(?:mcap|db3)$")
#: rosbag2 storage ids read here, and the file suffix of each.
STORAGE_SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}


@dataclass(frozen=True)
class RawMessage:
    """One recorded message: topic, type, CDR bytes, receive (log) and source (publish) time."""

    topic: str
    type: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass
class TopicSummary:
    """What the bag knows about one topic, merged over its files."""

    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list[QosProfile]
    type_hash: str
    schema_encoding: str
    schema_text: str
    message_count: int = 0


@dataclass
class FileSummary:
    """One storage file: path, size, time range, counts and chunk compressions."""

    path: Path
    size: int
    message_count: int
    start_ns: int
    end_ns: int
    compressions: set[str] = field(default_factory=set)
    profile: str = ""
    library: str = ""


def bag_files(path: Path) -> list[Path]:
    """The ``.mcap`` or ``.db3`` files of a bag folder (metadata order, else by split index) or the file."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"no such bag: '{path}'")
    if path.is_file():
        return [path]
    if (path / METADATA_FILE).exists():
        meta = read_metadata_file(path)
        if meta.storage_identifier not in STORAGE_SUFFIX:
            raise BagError(f"{path}: storage '{meta.storage_identifier}' is not supported "
                           "(mcap or sqlite3)")
        files = [file_in_bag(path, f.path) for f in meta.files]
        missing = [f.name for f in files if not f.exists()]
        if missing:
            raise BagError(f"{path}: file listed in metadata.yaml is missing: {missing[0]}")
        if files:
            return files
    files = [file_in_bag(path, p.name, "") for p in path.glob("*.mcap")] or \
        [file_in_bag(path, p.name, "") for p in path.glob("*.db3")]
    if not files:
        raise BagError(f"{path}: no .mcap or .db3 files in this folder")

    def order(p: Path) -> tuple[int, str]:
        match = _INDEX.search(p.name)
        return (int(match.group(1)) if match else -1, p.name)
    return sorted(files, key=order)


def check_complete(path: Path, stream: BinaryIO) -> None:
    """Raise BagError unless the file starts and ends with the MCAP magic."""
    stream.seek(0, 2)
    size = stream.tell()
    stream.seek(0)
    head = stream.read(8)
    if head != MAGIC:
        raise BagError(f"{path}: not an MCAP file")
    if size < 8 + 8 + 29:
        raise BagError(f"{path}: truncated MCAP file (try 'microdubins bag reindex')")
    stream.seek(size - 8)
    if stream.read(8) != MAGIC:
        raise BagError(f"{path}: truncated or unfinished MCAP file "
                       "(try 'microdubins bag reindex')")
    stream.seek(0)


class BagReader:
    """Open a bag (folder or .mcap) for reading; use as a context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.files = bag_files(self.path)
        self.metadata: BagMetadata | None = None
        if self.path.is_dir() and (self.path / METADATA_FILE).exists():
            self.metadata = read_metadata_file(self.path)
        self._streams: list[BinaryIO] = []
        self._readers: list[SeekingReader] = []      # the MCAP files' (reindex reads their metadata)
        self._db3: list[Db3File] = []
        self._sources: list[Callable[[list[str] | None, int | None], Iterator[RawMessage]]] = []
        self.file_summaries: list[FileSummary] = []
        self.topics: dict[str, TopicSummary] = {}
        try:
            for file in self.files:
                self._open(file)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close all files."""
        for stream in self._streams:
            stream.close()
        self._streams.clear()
        for db in self._db3:
            db.close()
        self._db3.clear()

    @property
    def storage_id(self) -> str:
        """rosbag2's storage id of the files: ``sqlite3`` for ``.db3`` ones, else ``mcap``."""
        return "sqlite3" if self._db3 and not self._readers else "mcap"

    @property
    def message_count(self) -> int:
        """Messages in all files."""
        return sum(f.message_count for f in self.file_summaries)

    @property
    def start_ns(self) -> int:
        """Earliest log time (0 for an empty bag)."""
        used = [f.start_ns for f in self.file_summaries if f.message_count]
        return min(used) if used else 0

    @property
    def end_ns(self) -> int:
        """Latest log time (0 for an empty bag)."""
        used = [f.end_ns for f in self.file_summaries if f.message_count]
        return max(used) if used else 0

    def _open(self, file: Path) -> None:
        if file.suffix == ".db3":
            self._open_db3(file)
            return
        try:
            stream = open(file, "rb")
        except OSError as exc:
            raise BagError(f"cannot open '{file}': {exc.strerror}") from None
        self._streams.append(stream)
        check_complete(file, stream)
        try:
            reader = make_reader(stream)
            assert isinstance(reader, SeekingReader)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                schemas, channels, counts, start, end, comps = _scan(stream)
            else:
                schemas, channels = summary.schemas, summary.channels
                stats = summary.statistics
                counts = dict(stats.channel_message_counts)
                start, end = stats.message_start_time, stats.message_end_time
                comps = {c.compression for c in summary.chunk_indexes}
        except (McapError, EOFError, ValueError, KeyError, OSError, AssertionError) as exc:
            raise BagError(f"{file}: unreadable MCAP file ({type(exc).__name__}: {exc})"
                           .splitlines()[0]) from None
        self._readers.append(reader)
        self._sources.append(functools.partial(self._file_messages, reader))
        self.file_summaries.append(FileSummary(
            path=file, size=file.stat().st_size, message_count=sum(counts.values()),
            start_ns=start, end_ns=end, compressions=comps, profile=header.profile,
            library=header.library))
        for cid, channel in channels.items():
            schema = schemas.get(channel.schema_id)
            self._merge_topic(channel, schema, counts.get(cid, 0))

    def _open_db3(self, file: Path) -> None:
        db = Db3File(file)
        self._db3.append(db)
        summary = db.summary
        self._sources.append(functools.partial(self._db3_messages, db))
        self.file_summaries.append(FileSummary(
            path=file, size=file.stat().st_size, message_count=summary.message_count,
            start_ns=summary.start_ns, end_ns=summary.end_ns, library="sqlite3"))
        if self.metadata is None and summary.ros_distro:   # a bare .db3: its schema table knows
            self.metadata = BagMetadata(ros_distro=summary.ros_distro, storage_identifier="sqlite3")
        for t in summary.topics:
            topic = self.topics.get(t.name)
            if topic is None:
                encoding, text = t.definition_encoding, t.definition_text
                if not text:    # before schema version 4 no definitions: the installed ones
                    found = message_definition(definition_type(t.name, t.type))
                    encoding, text = found.encoding, found.text
                topic = self.topics[t.name] = TopicSummary(
                    name=t.name, type=t.type, serialization_format=t.serialization_format,
                    offered_qos_profiles=t.offered_qos_profiles, type_hash=t.type_hash,
                    schema_encoding=encoding, schema_text=text)
            topic.message_count += t.message_count

    @staticmethod
    def _db3_messages(db: Db3File, topics: list[str] | None,
                      start_ns: int | None) -> Iterator[RawMessage]:
        for name, type_name, data, stamp in db.rows(topics, start_ns):
            yield RawMessage(name, type_name, data, stamp, stamp)

    def _merge_topic(self, channel: Channel, schema: Schema | None, count: int) -> None:
        topic = self.topics.get(channel.topic)
        if topic is None:
            try:
                qos = parse_profiles(channel.metadata.get("offered_qos_profiles", ""))
            except ValueError:
                qos = []
            topic = TopicSummary(
                name=channel.topic, type=schema.name if schema else "",
                serialization_format=channel.message_encoding, offered_qos_profiles=qos,
                type_hash=channel.metadata.get("topic_type_hash", ""),
                schema_encoding=schema.encoding if schema else "",
                schema_text=schema.data.decode("utf-8", "replace") if schema else "")
            self.topics[channel.topic] = topic
        topic.message_count += count

    def messages(self, topics: Iterable[str] | None = None,
                 start_ns: int | None = None) -> Iterator[RawMessage]:
        """Messages of the chosen topics (all if None) from ``start_ns`` on, by log time."""
        wanted = None if topics is None else list(topics)
        iters = [source(wanted, start_ns) for source in self._sources]
        yield from heapq.merge(*iters, key=lambda m: m.log_time_ns)

    def _file_messages(self, reader: SeekingReader, topics: list[str] | None,
                       start_ns: int | None) -> Iterator[RawMessage]:
        try:
            for schema, channel, message in reader.iter_messages(
                    topics=topics, start_time=start_ns, log_time_order=True):
                yield RawMessage(channel.topic, schema.name if schema else "",
                                 message.data, message.log_time, message.publish_time)
        except (McapError, EOFError, ValueError) as exc:
            raise BagError(f"{self.path}: corrupt data ({type(exc).__name__})") from None


def _scan(stream: BinaryIO) -> tuple[dict[int, Schema], dict[int, Channel], dict[int, int],
                                     int, int, set[str]]:
    """Linear scan of an unindexed (but complete) file for schemas, channels and counts."""
    from mcap.records import Chunk, Message
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    start, end = 0, 0
    comps: set[str] = set()
    stream.seek(0)
    for record in StreamReader(stream, skip_magic=False).records:
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Chunk):
            comps.add(record.compression)
        elif isinstance(record, Message):
            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
            start = record.log_time if not start else min(start, record.log_time)
            end = max(end, record.log_time)
    stream.seek(0)
    return schemas, channels, counts, start, end, comps
