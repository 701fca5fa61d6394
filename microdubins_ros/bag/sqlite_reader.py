"""rosbag2's sqlite3 storage (``.db3``, the default before Iron) read with the stdlib ``sqlite3``.

The layout is rosbag2_storage_sqlite3's (``sqlite_storage.cpp``): ``messages(id, topic_id,
timestamp, data)`` and ``topics(id, name, type, serialization_format)``, plus
``offered_qos_profiles`` (schema version 2, Eloquent on), the ``schema(schema_version,
ros_distro)`` and ``metadata(id, metadata_version, metadata)`` tables (version 3), and
``topics.type_description_hash`` with ``message_definitions(topic_type, encoding,
encoded_message_definition, type_description_hash)`` (version 4, Iron/Jazzy). A message has
one time, ``timestamp``, the receive time (rosbag2's ``recv_timestamp``); it is both the log and
the publish time here. Files are opened read-only; anything that is not such a database raises
:class:`BagError` with one line.
"""
from __future__ import annotations

import sqlite3
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.qos import QosProfile, parse_profiles

SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass
class Db3Topic:
    """One row of ``topics`` with its message count and definition (if the file stores one)."""

    id: int
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list[QosProfile]
    type_hash: str = ""
    definition_encoding: str = ""
    definition_text: str = ""
    message_count: int = 0


@dataclass
class Db3Summary:
    """What one ``.db3`` file holds: schema version, distro, topics, counts and time range."""

    schema_version: int
    ros_distro: str
    topics: list[Db3Topic] = field(default_factory=list)
    message_count: int = 0
    start_ns: int = 0
    end_ns: int = 0


def _columns(db: sqlite3.Connection, table: str) -> set[str]:
    return {row[1] for row in db.execute(f"PRAGMA table_info({table})")}


class Db3File:
    """An open ``.db3`` file (read-only); :attr:`summary` is read at open."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        try:
            with open(self.path, "rb") as f:
                head = f.read(len(SQLITE_MAGIC))
        except OSError as exc:
            raise BagError(f"cannot open '{self.path}': {exc.strerror}") from None
        if head != SQLITE_MAGIC:
            raise BagError(f"{self.path}: not an SQLite database (rosbag2 sqlite3 storage)")
        try:
            self.db = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True,
                                      check_same_thread=False)
            self.summary = self._read_summary()
        except sqlite3.Error as exc:
            raise BagError(f"{self.path}: unreadable sqlite3 bag ({type(exc).__name__}: {exc})"
                           .splitlines()[0]) from None

    def close(self) -> None:
        """Close the database."""
        self.db.close()

    def _read_summary(self) -> Db3Summary:
        db = self.db
        tables = {row[0] for row in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise BagError(f"{self.path}: not a rosbag2 sqlite3 bag (no topics/messages tables)")
        topic_columns = _columns(db, "topics")
        distro = ""
        if "schema" in tables:
            row = db.execute("SELECT schema_version, ros_distro FROM schema").fetchone()
            version, distro = (int(row[0]), str(row[1] or "")) if row else (3, "")
        else:
            version = 2 if "offered_qos_profiles" in topic_columns else 1
        qos = "offered_qos_profiles" if "offered_qos_profiles" in topic_columns else "''"
        type_hash = "type_description_hash" if "type_description_hash" in topic_columns else "''"
        definitions: dict[str, tuple[str, str]] = {}
        if "message_definitions" in tables:
            for topic_type, encoding, text in db.execute(
                    "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"):
                definitions[str(topic_type)] = (str(encoding), str(text))
        counts = {int(tid): (int(n), int(lo), int(hi)) for tid, n, lo, hi in db.execute(
            "SELECT topic_id, COUNT(*), MIN(timestamp), MAX(timestamp) FROM messages GROUP BY topic_id")}
        summary = Db3Summary(schema_version=version, ros_distro=distro)
        for tid, name, type_name, fmt, offered, thash in db.execute(
                f"SELECT id, name, type, serialization_format, {qos}, {type_hash} FROM topics ORDER BY id"):
            try:
                profiles = parse_profiles(str(offered or ""))
            except ValueError:
                profiles = []
            encoding, text = definitions.get(str(type_name), ("", ""))
            n, _, _ = counts.get(int(tid), (0, 0, 0))
            summary.topics.append(Db3Topic(int(tid), str(name), str(type_name), str(fmt), profiles,
                                           str(thash or ""), encoding, text, n))
        used = list(counts.values())
        summary.message_count = sum(n for n, _, _ in used)
        if used:
            summary.start_ns = min(lo for _, lo, _ in used)
            summary.end_ns = max(hi for _, _, hi in used)
        return summary

    def rows(self, topics: Sequence[str] | None = None,
             start_ns: int | None = None) -> Iterator[tuple[str, str, bytes, int]]:
        """(topic, type, data, timestamp) of the chosen topics, by timestamp (then id, the write
        order), from ``start_ns`` on."""
        where: list[str] = []
        params: list[object] = []
        if topics is not None:
            where.append(f"t.name IN ({','.join('?' * len(topics))})")
            params += list(topics)
        if start_ns is not None:
            where.append("m.timestamp >= ?")
            params.append(int(start_ns))
        sql = ("SELECT t.name, t.type, m.data, m.timestamp FROM messages m JOIN topics t ON m.topic_id = t.id"
               + (" WHERE " + " AND ".join(where) if where else "") + " ORDER BY m.timestamp, m.id")
        try:
            for name, type_name, data, stamp in self.db.execute(sql, params):
                yield str(name), str(type_name), bytes(data), int(stamp)
        except sqlite3.Error as exc:
            raise BagError(f"{self.path}: corrupt sqlite3 bag ({type(exc).__name__})") from None
