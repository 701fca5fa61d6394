"""Bag writer: a rosbag2-style folder of ROS 2 profile MCAP files, split by size or duration.

Each file gets the header profile ``ros2``, one ``ros2msg`` schema per type, one ``cdr``
channel per topic with ``offered_qos_profiles`` and ``topic_type_hash`` metadata, a
``rosbag2`` metadata record (at open and again at close), chunks with message indexes and a
full summary. Chunks are closed by size and by age, so a killed recorder loses little.

When a write fails (a full disk), writing stops for good: the file is cut back to its last
complete chunk (which frees the partial one's space), every further ``write`` raises the same
one-line :class:`BagError`, and ``close`` appends a summary rebuilt from what is on disk, or says
to run ``microdubins bag reindex`` after freeing space if even that cannot be written. A bag
folder deleted or moved while writing (:meth:`BagWriter.check_in_place`) stops it the same way,
with a line that says so.
"""
from __future__ import annotations

import errno
import itertools
import os
import struct
import time
import zlib
from collections import defaultdict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, NoReturn, cast

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC as MAGIC
from mcap.writer import CompressionType, IndexType, Writer

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.metadata import (
    METADATA_FILE,
    BagMetadata,
    FileInfo,
    TopicInfo,
    serialized_metadata,
    write_metadata_file,
)
from microdubins_ros.bag.msgdefs import MessageDefinition, definition_type, message_definition
from microdubins_ros.bag.qos import QosProfile, dump_profiles
from microdubins_ros.core.units import NS_PER_S

PROFILE = "ros2"
LIBRARY = "microdubins_ros (mcap-python)"
CHUNK_SIZE = 768 * 1024          # libmcap's default, which rosbag2 keeps
CHUNK_MAX_AGE_S = 0.5            # close a chunk at least this often (crash recovery)
MESSAGE_OVERHEAD = 31            # opcode + length + channel + sequence + two times
COMPRESSION = {"none": CompressionType.NONE, "": CompressionType.NONE,
               "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
DISK_FULL = (errno.ENOSPC, errno.EDQUOT)

# mcap 1.6 leaves Writer.flush/finish and RecordBuilder.end unannotated (no-untyped-call under
# --strict): the package calls them through these typed views.
flush_writer: Callable[[Writer], None] = Writer.flush
finish_writer: Callable[[Writer], None] = Writer.finish
end_records: Callable[[RecordBuilder], bytes] = RecordBuilder.end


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


def save_metadata(folder: Path, meta: BagMetadata) -> None:
    """Write metadata.yaml; if the disk is full, no temporary file stays and BagError says so."""
    try:
        write_metadata_file(folder, meta)
    except OSError as exc:   # write_metadata_file's temporary file (metadata.py names it)
        (Path(folder) / METADATA_FILE).with_suffix(".yaml.tmp").unlink(missing_ok=True)
        raise BagError(f"cannot write '{Path(folder) / METADATA_FILE}': {exc.strerror}") \
            from None


class _Sink:
    """The file under the MCAP writer: unbuffered (the writer hands over whole records), with a
    commit point after every complete group of records and a cut back to it after a failure."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o644)
        self.pos = 0
        self.good = 0    # end of the last committed group: everything before it is complete

    def write(self, data: bytes) -> int:
        """Write all of ``data`` (OSError, e.g. ENOSPC, with the part written still counted)."""
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            self.pos += n
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        """The write position (the MCAP writer's record offsets)."""
        return self.pos

    def flush(self) -> None:
        """Nothing is buffered here."""

    def commit(self) -> None:
        """Everything written so far is complete records."""
        self.good = self.pos

    def cut(self) -> None:
        """Drop what was written since the last commit (a partial record), freeing its space."""
        try:
            os.ftruncate(self.fd, self.good)
            os.lseek(self.fd, self.good, os.SEEK_SET)
        except OSError:
            pass     # the tail stays; reindex stops at the first damaged record anyway
        self.pos = self.good

    def close(self) -> None:
        """Close the file (nothing to flush)."""
        os.close(self.fd)


@dataclass
class _Topic:
    info: TopicInfo
    definition: MessageDefinition


@dataclass
class _File:
    path: Path
    sink: _Sink
    mcap: Writer
    channels: dict[int, int] = field(default_factory=dict)   # topic id -> channel id
    schemas: dict[str, int] = field(default_factory=dict)    # type -> schema id
    info: FileInfo = field(default_factory=lambda: FileInfo(path=""))
    end_ns: int = 0
    pending_bytes: int = 0
    pending_since: float = 0.0
    kept: tuple[int, int, int] = (0, 0, 0)   # count, start, end at the last commit

    def file_info(self) -> FileInfo:
        """The file's metadata entry, its duration brought up to date."""
        self.info.duration_ns = self.end_ns - self.info.starting_time_ns \
            if self.info.message_count else 0
        return self.info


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
        self._cut: _File | None = None      # the file writing stopped in, cut back
        self._kept_topics: list[int] = []   # per-topic counts at the last chunk written
        self._split_pending = False
        self._opened = False
        self._closed = False
        self.failure: BagError | None = None    # set when writing stopped (e.g. a full disk)
        self._folder_id: tuple[int, int] | None = None   # (device, inode) of the folder made
        self._gone = False                  # the folder was deleted or moved while writing
        self.metadata = BagMetadata(custom_data=dict(custom_data or {}))

    # ---- lifecycle ----------------------------------------------------------------------
    def open(self) -> BagWriter:
        """Create the folder (never an existing one) and the first file; on failure neither
        stays (a full disk must not leave an empty folder)."""
        check_new_bag_folder(self.folder)
        created = list(itertools.takewhile(lambda p: not p.exists(),
                                           [self.folder, *self.folder.parents]))
        try:
            self.folder.mkdir(parents=True)
        except OSError as exc:
            raise BagError(f"cannot create output folder '{self.folder}': {exc.strerror}") \
                from None
        try:
            self._open_file()
        except BagError:
            for folder in created:
                try:
                    folder.rmdir()
                except OSError:
                    break
            raise
        self._opened = True
        self._folder_id = _file_id(self.folder)
        return self

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> BagMetadata:
        """Finish the current file (summary, final metadata) and write metadata.yaml; idempotent.

        If writing stopped, the bag is finished with what was complete if possible, and
        BagError (one line) says what was kept and whether ``bag reindex`` is needed."""
        if self._closed or not self._opened:
            self._closed = True
            return self.metadata
        try:
            self.check_in_place()   # e.g. a split failed because the folder had been deleted
        except BagError:
            pass
        self._closed = True
        if self._gone:          # nothing to finish where the bag was: no metadata.yaml, no advice
            assert self.failure is not None
            raise BagError(str(self.failure))
        try:
            self._close_file()
        except BagError:
            pass     # self.failure tells
        complete = True
        if self._cut is not None:
            complete = self._finish_cut(self._cut)
            self._files.append(self._cut.file_info())
            self._cut = None
        try:
            if complete:
                save_metadata(self.folder, self._bag_metadata())
        except BagError as exc:
            complete = False
            self.failure = self.failure or exc
        if self.failure is not None:
            outcome = "the bag is closed with its complete chunks" if complete else \
                f"run 'microdubins bag reindex {self.folder}' after freeing space"
            raise BagError(f"{self.failure}; {outcome}")
        return self.metadata

    @property
    def file_paths(self) -> list[Path]:
        """Storage files so far, in order."""
        return [self.folder / f.path for f in self._files] + [
            f.path for f in (self._cut, self._file) if f is not None]

    # ---- topics and messages ------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos: Sequence[QosProfile] = (),
                  type_hash: str = "", serialization_format: str = "cdr") -> int:
        """Register a topic (idempotent by name) and return its id for :meth:`write`."""
        if name in self._topic_ids:
            return self._topic_ids[name]
        topic_id = len(self._topics)
        info = TopicInfo(name=name, type=type_name, serialization_format=serialization_format,
                         offered_qos_profiles=list(offered_qos), type_description_hash=type_hash)
        # a service-event topic's schema holds its service's definition (Jazzy's layout)
        self._topics.append(_Topic(info, self._definition_source(definition_type(name, type_name))))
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
            raise BagError(str(self.failure or "bag writer is not open"))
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

    def check_in_place(self) -> None:
        """Stop writing for good (BagError, one line) if the bag folder or its open file was
        deleted, moved or replaced since ``open``: the data would go to a file nobody can find
        (a full disk's advice, ``bag reindex``, would be wrong). The recorder calls it on its
        chunk timer. A moved folder's open file is still finished (summary) where it now is."""
        f = self._file
        if self._gone or not self._opened or self._closed:
            return
        try:
            deleted = f is not None and os.fstat(f.sink.fd).st_nlink == 0
        except OSError:
            deleted = True
        if not deleted and _file_id(self.folder) == self._folder_id:
            return
        kept = sum(info.message_count for info in self._file_infos())
        self._gone = True
        try:
            self._close_file()
        except BagError:
            pass
        if self._cut is not None:
            self._cut.sink.close()
        self._file = self._cut = None
        what = "was deleted" if deleted else "was deleted or moved"
        self.failure = BagError(f"bag folder '{self.folder}' {what} while recording: recording "
                                f"stopped after {kept} messages (they were in it)")
        raise BagError(str(self.failure))

    def split(self) -> None:
        """Close the current file and continue in the next ``<name>_<n>.mcap``."""
        if self.failure is not None:
            raise BagError(str(self.failure))
        self._split_pending = False
        self._close_file()
        self._open_file()

    # ---- internals ------------------------------------------------------------------------
    def _file_size(self, f: _File) -> int:
        return f.sink.pos + f.pending_bytes

    def _flush_chunk(self, f: _File) -> None:
        try:
            flush_writer(f.mcap)
        except OSError as exc:
            self._stop(exc, f)
        f.pending_bytes = 0
        self._commit(f)

    def _commit(self, f: _File) -> None:
        """All of ``f`` written so far is complete: remember its end and the counts it holds."""
        f.sink.commit()
        f.kept = (f.info.message_count, f.info.starting_time_ns, f.end_ns)
        self._kept_topics = [t.info.message_count for t in self._topics]

    def _stop(self, exc: OSError, f: _File | None, path: Path | None = None) -> NoReturn:
        """Stop writing for good: cut ``f`` back to its last complete chunk, raise one line."""
        if f is not None:
            f.sink.cut()
            f.info.message_count, f.info.starting_time_ns, f.end_ns = f.kept
            for k, topic in enumerate(self._topics):  # topics added since that chunk kept none
                topic.info.message_count = self._kept_topics[k] if k < len(self._kept_topics) else 0
            self._file, self._cut = None, f
        kept = sum(info.message_count for info in self._file_infos())
        what = "disk full" if exc.errno in DISK_FULL else "writing stopped"
        where = f"'{path or (f.path if f else self.folder)}': {exc.strerror}"
        self.failure = BagError(f"{what} after {kept} messages: {where}"
                                if kept or self._files else f"{what}: cannot start {where}")
        raise BagError(str(self.failure)) from None

    def _open_file(self) -> None:
        index = len(self._files)
        path = self.folder / f"{self.name}_{index}.mcap"
        try:
            sink = _Sink(path)
        except OSError as exc:
            if exc.errno in DISK_FULL:
                self._stop(exc, None, path)
            raise BagError(f"cannot create '{path}': {exc.strerror}") from None
        # the writer uses only write, tell and flush of its stream (it closes only a file it opened)
        writer = Writer(cast(IO[bytes], sink), chunk_size=1 << 62, compression=COMPRESSION[self.compression],
                        index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                        use_chunking=True, use_statistics=True, use_summary_offsets=True,
                        enable_crcs=True)
        f = _File(path=path, sink=sink, mcap=writer, info=FileInfo(path=path.name))
        try:
            writer.start(profile=PROFILE, library=LIBRARY)
            writer.add_metadata("rosbag2", {"serialized_metadata":
                                            serialized_metadata(self._bag_metadata(f))})
        except OSError as exc:   # nothing of this file is worth keeping
            sink.close()
            path.unlink(missing_ok=True)
            self._stop(exc, None, path)
        self._commit(f)
        self._file = f
        for topic_id in range(len(self._topics)):
            self._register(f, topic_id)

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
            self._channel_metadata(topic_id))

    def _channel_metadata(self, topic_id: int) -> dict[str, str]:
        """A channel's metadata, as rosbag2 stores it (its QoS offers and type hash)."""
        info = self._topics[topic_id].info
        return {"offered_qos_profiles": dump_profiles(info.offered_qos_profiles),
                "topic_type_hash": info.type_description_hash}

    def _close_file(self) -> None:
        f = self._file
        if f is None:
            return
        try:
            f.mcap.add_metadata("rosbag2", {"serialized_metadata":
                                            serialized_metadata(self._bag_metadata())})
            finish_writer(f.mcap)
        except OSError as exc:
            self._stop(exc, f)
        self._commit(f)
        self._file = None
        self._files.append(f.file_info())
        f.sink.close()

    def _finish_cut(self, f: _File) -> bool:
        """Complete the file writing stopped in: a last rosbag2 metadata record and a summary
        rebuilt from its records on disk; False (cut back again) if they cannot be written."""
        try:
            index = _DiskIndex(f.sink.fd, f.sink.good)
            data = RecordBuilder()
            Metadata(name="rosbag2", metadata={"serialized_metadata": serialized_metadata(
                self._bag_metadata(f))}).write(data)
            index.metadata.append(MetadataIndex(offset=f.sink.good, length=data.count,
                                                name="rosbag2"))
            DataEnd(data_section_crc=0).write(data)
            head = end_records(data)
            f.sink.write(head + index.summary(f.sink.good + len(head), *self._records_of(f)))
            return True
        except (OSError, struct.error, UnicodeDecodeError):
            f.sink.cut()
            return False
        finally:
            f.sink.close()

    def _records_of(self, f: _File) -> tuple[list[Schema], list[Channel]]:
        """The schema and channel records ``f`` registered (for its summary)."""
        types = {t.info.type: t.definition for t in self._topics}
        schemas = [Schema(id=sid, name=name, encoding=types[name].encoding,
                          data=types[name].text.encode("utf-8")) for name, sid in f.schemas.items()]
        channels = [Channel(id=cid, topic=self._topics[tid].info.name,
                            message_encoding=self._topics[tid].info.serialization_format,
                            schema_id=f.schemas[self._topics[tid].info.type],
                            metadata=self._channel_metadata(tid))
                    for tid, cid in f.channels.items()]
        return schemas, channels

    def _file_infos(self, current: _File | None = None) -> list[FileInfo]:
        """Every file's metadata entry: closed, cut back and current ones, in order."""
        live = [f for f in (self._cut, self._file) if f is not None]
        if current is not None and all(current is not f for f in live):
            live.append(current)
        return list(self._files) + [f.file_info() for f in live]

    def _bag_metadata(self, current: _File | None = None) -> BagMetadata:
        files = self._file_infos(current)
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


def _file_id(path: Path) -> tuple[int, int] | None:
    """(device, inode) of ``path``, or None if it is gone."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino


class _DiskIndex:
    """The chunk, message and metadata indexes of an MCAP file's complete records on disk, read
    record header by record header (chunk contents are not read)."""

    def __init__(self, fd: int, end: int) -> None:
        self.chunks: list[ChunkIndex] = []
        self.metadata: list[MetadataIndex] = []
        self.counts: dict[int, int] = defaultdict(int)    # channel id -> messages
        pos = len(MAGIC)
        while pos + 9 <= end:
            opcode, length = struct.unpack("<BQ", os.pread(fd, 9, pos))
            body = pos + 9
            if opcode == Opcode.CHUNK:
                start, stop, size, _, n = struct.unpack("<QQQII", os.pread(fd, 32, body))
                (records,) = struct.unpack("<Q", os.pread(fd, 8, body + 32 + n))
                self.chunks.append(ChunkIndex(
                    message_start_time=start, message_end_time=stop, chunk_start_offset=pos,
                    chunk_length=9 + length, message_index_offsets={}, message_index_length=0,
                    compression=os.pread(fd, n, body + 32).decode(), compressed_size=records,
                    uncompressed_size=size))
            elif opcode == Opcode.MESSAGE_INDEX and self.chunks:
                channel, entry_bytes = struct.unpack("<HI", os.pread(fd, 6, body))
                self.chunks[-1].message_index_offsets[channel] = pos
                self.chunks[-1].message_index_length += 9 + length
                self.counts[channel] += entry_bytes // 16    # (log time, offset) per message
            elif opcode == Opcode.METADATA:
                (n,) = struct.unpack("<I", os.pread(fd, 4, body))
                self.metadata.append(MetadataIndex(offset=pos, length=9 + length,
                                                   name=os.pread(fd, n, body + 4).decode()))
            pos = body + length

    def summary(self, start: int, schemas: list[Schema], channels: list[Channel]) -> bytes:
        """Summary section, footer and closing magic for a data section ending at ``start``,
        laid out as mcap's Writer.finish() does."""
        stats = Statistics(
            message_count=sum(self.counts.values()), schema_count=len(schemas),
            channel_count=len(channels), attachment_count=0, metadata_count=len(self.metadata),
            chunk_count=len(self.chunks), channel_message_counts=dict(self.counts),
            message_start_time=min((c.message_start_time for c in self.chunks), default=0),
            message_end_time=max((c.message_end_time for c in self.chunks), default=0))
        out = RecordBuilder()
        offsets = []
        groups: list[tuple[Opcode, Sequence[McapRecord]]] = [
            (Opcode.SCHEMA, schemas), (Opcode.CHANNEL, channels), (Opcode.STATISTICS, [stats]),
            (Opcode.CHUNK_INDEX, self.chunks), (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, self.metadata)]
        for opcode, group in groups:
            group_start = out.count
            for record in group:
                record.write(out)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=start + group_start,
                                         group_length=out.count - group_start))
        offset_start = start + out.count
        for offset in offsets:
            offset.write(out)
        summary = end_records(out)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, start, offset_start),
                         zlib.crc32(summary))
        Footer(summary_start=start, summary_offset_start=offset_start,
               summary_crc=crc).write(out)
        return summary + end_records(out) + MAGIC
