"""rosbag2 sqlite3 (``.db3``) bags (issue 22 item 4): read with the stdlib in ``bag info``, the
reader (so ``replay`` and ``plot``) and ``bag convert IN OUT`` (db3 -> MCAP, payloads byte for
byte, offered QoS kept; the result reads in ``rosbags`` and here).

The files are written as rosbag2_storage_sqlite3 lays them out (``sqlite_storage.cpp``): Jazzy's
schema version 4 (``schema``, ``metadata``, ``topics`` with ``type_description_hash``,
``message_definitions``, ``messages`` with its timestamp index) in a bag folder, and a Foxy-era
version 2 file (no ``schema`` table, integer QoS policies, no definitions) on its own.
"""
from __future__ import annotations

import signal
import sqlite3
from pathlib import Path
from typing import Any

import pytest
from geometry_msgs.msg import Pose, PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import String
from test_bag_rosbag2_compat import foxy_qos

from helpers import PYTHON, Processes, microdubins_here, stop
from microdubins_ros.bag.metadata import BagMetadata, FileInfo, TopicInfo, write_metadata_file
from microdubins_ros.bag.msgdefs import installed_type_hash, message_definition
from microdubins_ros.bag.qos import QosProfile, dump_profiles
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.trajectory import load_run

T0 = 1_700_000_000_000_000_000
GAP = 100_000_000
LATCHED = QosProfile(history="unknown", depth=0, reliability="reliable", durability="transient_local")
VOLATILE = QosProfile(history="unknown", depth=0, reliability="reliable", durability="volatile")


def poses(i: int) -> PoseArray:
    msg = PoseArray()
    msg.header.frame_id = "map"
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(T0 + i * GAP, 1_000_000_000)
    msg.poses = [Pose() for _ in range(2)]
    msg.poses[0].position.x, msg.poses[1].position.y = 0.1 * i, -0.2 * i
    msg.poses[0].orientation.w = msg.poses[1].orientation.w = 1.0
    return msg


#: (name, type, offered QoS, messages)
TOPICS = [("/chatter", "std_msgs/msg/String", [VOLATILE], [String(data=f"hello {i}") for i in range(3)]),
          ("/robots/poses", "geometry_msgs/msg/PoseArray", [LATCHED, VOLATILE], [poses(i) for i in range(4)])]


def write_db3(path: Path, version: int) -> list[tuple[str, bytes, int]]:
    """A .db3 as rosbag2 writes it; its (topic, data, timestamp) rows in write order."""
    db = sqlite3.connect(path)
    if version >= 3:
        db.execute("CREATE TABLE schema(schema_version INTEGER PRIMARY KEY, ros_distro TEXT NOT NULL)")
        db.execute("CREATE TABLE metadata(id INTEGER PRIMARY KEY, metadata_version INTEGER NOT NULL, "
                   "metadata TEXT NOT NULL)")
        db.execute("INSERT INTO schema VALUES (?, ?)", (version, "jazzy"))
    extra = ", type_description_hash TEXT NOT NULL" if version >= 4 else ""
    db.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
               f"serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL{extra})")
    if version >= 4:
        db.execute("CREATE TABLE message_definitions(id INTEGER PRIMARY KEY, topic_type TEXT NOT NULL, "
                   "encoding TEXT NOT NULL, encoded_message_definition TEXT NOT NULL, "
                   "type_description_hash TEXT NOT NULL)")
    db.execute("CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
               "timestamp INTEGER NOT NULL, data BLOB NOT NULL)")
    db.execute("CREATE INDEX timestamp_idx ON messages (timestamp ASC)")
    rows = []
    for tid, (name, type_name, qos, msgs) in enumerate(TOPICS, start=1):
        profiles = dump_profiles(qos) if version >= 4 else foxy_qos(2 if qos[0] is VOLATILE else 1)
        if version >= 4:
            type_hash = installed_type_hash(type_name)
            db.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', ?, ?)", (tid, name, type_name, profiles, type_hash))
            definition = message_definition(type_name)
            db.execute("INSERT INTO message_definitions (topic_type, encoding, encoded_message_definition, "
                       "type_description_hash) VALUES (?, ?, ?, ?)",
                       (type_name, definition.encoding, definition.text, type_hash))
        else:
            db.execute("INSERT INTO topics VALUES (?, ?, ?, 'cdr', ?)", (tid, name, type_name, profiles))
        for i, msg in enumerate(msgs):
            stamp = T0 + i * GAP + tid          # interleaved topics, written topic by topic
            data = serialize_message(msg)
            db.execute("INSERT INTO messages (topic_id, timestamp, data) VALUES (?, ?, ?)", (tid, stamp, data))
            rows.append((name, data, stamp))
    db.commit()
    db.close()
    return rows


@pytest.fixture(scope="module")
def jazzy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[tuple[str, bytes, int]]]:
    """A Jazzy sqlite3 bag folder: jazzy_0.db3 and its metadata.yaml (storage sqlite3)."""
    folder = tmp_path_factory.mktemp("db3") / "jazzy"
    folder.mkdir()
    rows = write_db3(folder / "jazzy_0.db3", 4)
    stamps = [s for _, _, s in rows]
    meta = BagMetadata(storage_identifier="sqlite3", ros_distro="jazzy", message_count=len(rows),
                       starting_time_ns=min(stamps), duration_ns=max(stamps) - min(stamps),
                       files=[FileInfo("jazzy_0.db3", min(stamps), max(stamps) - min(stamps), len(rows))],
                       topics=[TopicInfo(n, t, "cdr", q, installed_type_hash(t), len(m)) for n, t, q, m in TOPICS])
    write_metadata_file(folder, meta)
    return folder, rows


@pytest.fixture(scope="module")
def foxy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[tuple[str, bytes, int]]]:
    path = tmp_path_factory.mktemp("db3") / "foxy.db3"
    return path, write_db3(path, 2)


def by_time(rows: list[tuple[str, bytes, int]]) -> list[tuple[str, bytes, int]]:
    return sorted(rows, key=lambda r: r[2])


@pytest.mark.parametrize("which", ["jazzy", "foxy"])
def test_the_reader_reads_db3_bags_in_timestamp_order(which: str, request: pytest.FixtureRequest) -> None:
    bag, rows = request.getfixturevalue(which)
    with BagReader(bag) as reader:
        assert reader.storage_id == "sqlite3"
        got = [(m.topic, m.data, m.log_time_ns) for m in reader.messages()]
        assert got == by_time(rows)
        assert [m.topic for m in reader.messages(topics=["/chatter"], start_ns=T0 + GAP)] == ["/chatter"] * 2
        poses_topic = reader.topics["/robots/poses"]
        assert poses_topic.message_count == 4 and poses_topic.schema_encoding == "ros2msg"
        assert [p.durability for p in poses_topic.offered_qos_profiles] == (
            ["transient_local", "volatile"] if which == "jazzy" else ["transient_local"])


def test_bag_info_of_a_db3_folder_and_file(jazzy: Any, foxy: Any) -> None:
    out = microdubins_here("bag", "info", str(jazzy[0]))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert "Storage id:        sqlite3" in lines and "ROS Distro:        jazzy" in lines, out.stdout
    assert "Messages:          7" in lines
    assert any("Topic: /robots/poses | Type: geometry_msgs/msg/PoseArray | Count: 4 | "
               "Serialization Format: cdr" in line for line in lines)
    assert microdubins_here("bag", "info", "-t", str(foxy[0])).stdout.split() == ["/chatter", "/robots/poses"]
    bad = foxy[0].with_name("not_a_bag.db3")
    bad.write_bytes(b"SQLite format 3\x00" + b"\x00" * 100)
    result = microdubins_here("bag", "info", str(bad))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr


def test_plot_reads_a_db3_bag_as_its_mcap_conversion(foxy: Any, tmp_path: Path) -> None:
    out = tmp_path / "converted"
    assert microdubins_here("bag", "convert", str(foxy[0]), str(out)).returncode == 0
    with BagReader(foxy[0]) as db3, BagReader(out) as mcap:
        a, b = load_run(db3), load_run(mcap)
    assert len(a.paths) == 2 and len(a.paths[0]) == 4 and a == b
    png = tmp_path / "run.png"
    result = microdubins_here("plot", str(foxy[0]), "-o", str(png))
    assert result.returncode == 0 and png.stat().st_size > 0, result.stderr


@pytest.mark.parametrize("which", ["jazzy", "foxy"])
def test_convert_db3_to_mcap_byte_faithful_with_qos(which: str, request: pytest.FixtureRequest,
                                                    tmp_path: Path) -> None:
    from rosbags.rosbag2 import Reader
    bag, rows = request.getfixturevalue(which)
    out = tmp_path / "out"
    result = microdubins_here("bag", "convert", str(bag), str(out))
    assert result.returncode == 0 and "7 messages, 2 topics" in result.stdout, result
    with BagReader(bag) as source, BagReader(out) as converted:
        assert converted.storage_id == "mcap"
        assert [(m.topic, m.data, m.log_time_ns) for m in converted.messages()] == by_time(rows)
        for name, topic in source.topics.items():
            assert converted.topics[name].offered_qos_profiles == topic.offered_qos_profiles
            assert converted.topics[name].type == topic.type
    with Reader(out) as reader:                       # rosbags: another reader of the output
        assert reader.message_count == len(rows)
        got = [(c.topic, bytes(data), t) for c, t, data in reader.messages()]
        assert got == by_time(rows)
        qos = {c.topic: [(q.reliability.name.lower(), q.durability.name.lower(), q.depth)
                         for q in c.ext.offered_qos_profiles] for c in reader.connections}
        with BagReader(bag) as source:
            assert qos == {n: [(q.reliability, q.durability, q.depth) for q in t.offered_qos_profiles]
                           for n, t in source.topics.items()}
    assert deserialize_message(rows[0][1], String).data == "hello 0"
    assert microdubins_here("bag", "convert", str(bag), str(out)).returncode == 2   # never overwrites


@pytest.mark.ros
@pytest.mark.slow
def test_replay_plays_a_db3_bag(jazzy: Any) -> None:
    from helpers import PrivateNode
    listener = PrivateNode("db3_listener")
    got: list[bytes] = []
    try:
        listener.node.create_subscription(String, "/chatter", got.append, 10, raw=True)
        with Processes() as procs:
            proc = procs.start([PYTHON, "-m", "microdubins_ros.cli", "replay", str(jazzy[0]),
                                "--topics", "/chatter", "--wait-for-subscribers", "/chatter",
                                "--discovery-wait", "1"])
            listener.spin_while(proc, 60)
            rc, _, err = stop(proc, signal.SIGINT)
        assert rc == 0, err
        sent = [data for name, data, _ in by_time(jazzy[1]) if name == "/chatter"]
        assert [deserialize_message(g, String).data for g in got] == [deserialize_message(s, String).data for s in sent]
    finally:
        listener.close()
