"""Recover a bag whose recorder died (SIGKILL, power loss): rebuild files and metadata.yaml.

Each ``.mcap`` that lacks its footer is read record by record up to the first damaged or
missing byte; every schema, channel, metadata record and every message of an intact chunk
is written again into a complete file (summary, statistics, chunk and message indexes),
which replaces the damaged one. Then ``metadata.yaml`` is written from all files.

If a rebuilt file or ``metadata.yaml`` cannot be written (a full disk), BagError says so in one
line and no temporary file stays; the damaged file is left as it was, for another try.
"""
from __future__ import annotations

import os
import re
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.metadata import BagMetadata, FileInfo, TopicInfo, file_in_bag, metadata_from_node
from microdubins_ros.bag.reader import MAGIC, BagReader
from microdubins_ros.bag.writer import CHUNK_SIZE, COMPRESSION, finish_writer, flush_writer, save_metadata
from microdubins_ros.core.yaml_file import load_yaml_text


@dataclass
class RecoveryReport:
    """What reindex did to one file."""

    path: Path
    rewritten: bool
    messages: int


def _is_complete(path: Path) -> bool:
    try:
        with BagReader(path):
            return True
    except BagError:
        return False


class _Rewriter:
    """Copies readable records into a new, complete MCAP file."""

    def __init__(self, dst: BinaryIO, header: Header, compression: str) -> None:
        comp = COMPRESSION.get(compression or "none", CompressionType.NONE)
        self.writer = Writer(dst, chunk_size=CHUNK_SIZE, compression=comp)
        self.writer.start(profile=header.profile, library=header.library)
        self.schema_ids: dict[int, int] = {}
        self.channel_ids: dict[int, int] = {}
        self.messages = 0

    def emit(self, record: object) -> None:
        """Write one schema, channel, message or metadata record."""
        w = self.writer
        if isinstance(record, Schema) and record.id not in self.schema_ids:
            self.schema_ids[record.id] = w.register_schema(record.name, record.encoding,
                                                           record.data)
        elif isinstance(record, Channel) and record.id not in self.channel_ids:
            self.channel_ids[record.id] = w.register_channel(
                record.topic, record.message_encoding,
                self.schema_ids.get(record.schema_id, 0), dict(record.metadata))
        elif isinstance(record, Message) and record.channel_id in self.channel_ids:
            w.add_message(self.channel_ids[record.channel_id], record.log_time, record.data,
                          record.publish_time, record.sequence)
            self.messages += 1
        elif isinstance(record, Metadata):
            w.add_metadata(record.name, dict(record.metadata))

    def chunk(self, chunk: Chunk) -> None:
        """Copy an intact chunk's records (a chunk failing its CRC is skipped whole)."""
        try:
            inner = list(breakup_chunk(chunk, validate_crc=True))
        except (McapError, ValueError, EOFError):
            return
        for item in inner:
            self.emit(item)
        flush_writer(self.writer)


def _readable_records(src: BinaryIO) -> Iterator[object]:
    """The records of ``src`` up to its first damaged or missing byte (read errors end it)."""
    records = StreamReader(src, skip_magic=False, emit_chunks=True, validate_crcs=False).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except (McapError, EOFError, ValueError, OSError, struct.error):
            return   # the damaged tail: everything before it is kept
        yield record


def _copy_readable(src: BinaryIO, dst: BinaryIO) -> int:
    """Write the readable records of ``src`` into ``dst`` as a complete file; messages copied."""
    header = Header(profile="ros2", library="microdubins_ros reindex")
    out: _Rewriter | None = None
    for record in _readable_records(src):
        if isinstance(record, Header):
            header = record
            continue
        if out is None:
            out = _Rewriter(dst, header, record.compression if isinstance(record, Chunk) else "")
        if isinstance(record, Chunk):
            out.chunk(record)
        else:
            out.emit(record)
    if out is None:
        out = _Rewriter(dst, header, "")
    finish_writer(out.writer)
    return out.messages


def recover_file(path: Path) -> RecoveryReport:
    """Rewrite one damaged MCAP file from its readable records; returns what was kept.

    The new file is written beside it and renamed over it only when complete; if it cannot be
    written, it is removed and BagError says so in one line."""
    tmp = path.with_name(path.name + ".reindex.tmp")
    with open(path, "rb") as src:
        if src.read(8) != MAGIC:
            raise BagError(f"{path}: not an MCAP file, cannot reindex")
        src.seek(0)
        try:
            with open(tmp, "wb") as dst:
                count = _copy_readable(src, dst)
            os.replace(tmp, path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise BagError(f"cannot write the rebuilt '{path}': {exc.strerror}; free space and "
                           "run 'microdubins bag reindex' again") from None
        except BaseException:
            tmp.unlink(missing_ok=True)
            raise
    return RecoveryReport(path=path, rewritten=True, messages=count)


def _bag_files_on_disk(folder: Path) -> list[Path]:
    pattern = re.compile(r"_(\d+)\.mcap$")
    files = [file_in_bag(folder, p.name, "") for p in folder.glob("*.mcap")]

    def order(p: Path) -> tuple[int, str]:
        match = pattern.search(p.name)
        return (int(match.group(1)) if match else -1, p.name)
    return sorted(files, key=order)


def build_metadata(folder: Path, files: list[Path]) -> BagMetadata:
    """metadata.yaml content from complete files (counts from their statistics)."""
    meta = BagMetadata()
    topics: dict[str, TopicInfo] = {}
    for file in files:
        with BagReader(file) as bag:
            summary = bag.file_summaries[0]
            meta.files.append(FileInfo(
                path=file.name, starting_time_ns=summary.start_ns,
                duration_ns=summary.end_ns - summary.start_ns if summary.message_count else 0,
                message_count=summary.message_count))
            for name, topic in bag.topics.items():
                info = topics.setdefault(name, TopicInfo(
                    name=name, type=topic.type, serialization_format=topic.serialization_format,
                    offered_qos_profiles=list(topic.offered_qos_profiles),
                    type_description_hash=topic.type_hash))
                info.message_count += topic.message_count
            custom = _custom_data(bag)
            if custom:
                meta.custom_data = custom
    meta.topics = list(topics.values())
    meta.message_count = sum(f.message_count for f in meta.files)
    used = [f for f in meta.files if f.message_count]
    if used:
        meta.starting_time_ns = min(f.starting_time_ns for f in used)
        meta.duration_ns = max(f.starting_time_ns + f.duration_ns for f in used) \
            - meta.starting_time_ns
    return meta


def _custom_data(bag: BagReader) -> dict[str, str]:
    last: dict[str, str] = {}
    for reader in bag._readers:  # noqa: SLF001 - same package
        try:
            for record in reader.iter_metadata():
                if record.name == "rosbag2" and record.metadata.get("serialized_metadata"):
                    node = load_yaml_text(record.metadata["serialized_metadata"])
                    last = metadata_from_node(node).custom_data
        except (McapError, yaml.YAMLError, ValueError, KeyError, TypeError):
            continue
    return last


def reindex(folder: str | Path) -> list[RecoveryReport]:
    """Repair every damaged file of a bag folder and rewrite its metadata.yaml."""
    folder = Path(folder)
    if not folder.is_dir():
        raise BagError(f"no such bag folder: '{folder}'")
    files = _bag_files_on_disk(folder)
    if not files:
        raise BagError(f"{folder}: no .mcap files in this folder")
    reports = []
    for file in files:
        if _is_complete(file):
            with BagReader(file) as bag:
                reports.append(RecoveryReport(file, False, bag.message_count))
        else:
            reports.append(recover_file(file))
    try:
        save_metadata(folder, build_metadata(folder, files))
    except BagError as exc:
        raise BagError(f"{exc}; free space and run 'microdubins bag reindex' again") from None
    return reports
