"""Bags as older rosbag2 versions wrote them, built here with the mcap library (no fetched
files): metadata.yaml version 4 (no ``files``, no ros_distro), QoS YAML with integer enums
and Foxy's Fast DDS "infinite" {2147483647 s, 4294967295 ns}, no topic_type_hash, no
``rosbag2`` metadata record, zstd chunks, a relative topic name, a pre-Foxy ``pkg/Type``
type name and a service-event topic (``pkg/srv/Name_Event``); plus a file with no summary.
Read, `bag info`, and replayed to a listener with equal values."""
from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from mcap.writer import CompressionType, IndexType, Writer
from rcl_interfaces.msg import Log
from rcl_interfaces.srv import GetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String

from helpers import PrivateNode, assert_all_same, microdubins, stop
from microdubins_ros.bag.qos import parse_profiles
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.nodes.messages import message_class

T0 = 1_585_866_235_112_411_371
FOXY_INF = "    sec: 2147483647\n    nsec: 4294967295"


def foxy_qos(durability: int, lifespan: str = FOXY_INF) -> str:
    """A channel's offered_qos_profiles as rosbag2 Foxy wrote it (integers, Foxy infinite)."""
    return ("- history: 3\n  depth: 0\n  reliability: 1\n"
            f"  durability: {durability}\n  deadline:\n{FOXY_INF}\n  lifespan:\n{lifespan}\n"
            f"  liveliness: 1\n  liveliness_lease_duration:\n{FOXY_INF}\n"
            "  avoid_ros_namespace_conventions: false")


def event(i: int) -> Any:
    msg = GetParameters.Event()
    msg.info.event_type = 1
    msg.info.sequence_number = i
    msg.request = [GetParameters.Request(names=[f"p{i}"])]
    return msg


TOPICS = [  # (channel topic, schema name, qos yaml, message factory)
    ("chatter", "std_msgs/msg/String", foxy_qos(2), lambda i: String(data=f"hello {i}")),
    ("/old_log", "rcl_interfaces/msg/Log", foxy_qos(1, "    sec: 10\n    nsec: 0"),
     lambda i: Log(msg=f"log {i}", level=20, name="talker")),
    ("/legacy_type", "std_msgs/String", foxy_qos(2), lambda i: String(data=f"legacy {i}")),
    ("/params/_service_event", "rcl_interfaces/srv/GetParameters_Event", foxy_qos(2), event),
]
COUNT = 5


def expected(topic: str) -> list[Any]:
    factory = {t[0]: t[3] for t in TOPICS}[topic]
    return [factory(i) for i in range(COUNT)]


# Serialized once: rclpy leaves CDR padding bytes uninitialized, so serializing the same
# message twice need not give the same bytes.
PAYLOADS = {t[0]: [serialize_message(m) for m in expected(t[0])] for t in TOPICS}


METADATA_V4 = """rosbag2_bagfile_information:
  version: 4
  storage_identifier: mcap
  relative_file_paths:
    - legacy.mcap
  duration:
    nanoseconds: {duration}
  starting_time:
    nanoseconds_since_epoch: {start}
  message_count: {count}
  topics_with_message_count:
{topics}  compression_format: ""
  compression_mode: ""
"""


def write_legacy_bag(folder: Path) -> Path:
    """A rosbag2-Foxy-style bag folder (metadata v4) with one zstd-chunked MCAP file."""
    folder.mkdir(parents=True)
    with open(folder / "legacy.mcap", "wb") as stream:
        w = Writer(stream, compression=CompressionType.ZSTD, chunk_size=256)
        w.start(profile="ros2", library="mcap go #(devel)")
        channels = []
        for topic, type_name, qos, _ in TOPICS:
            schema = w.register_schema(type_name, "ros2msg", b"# definition not needed here")
            channels.append(w.register_channel(topic, "cdr", schema,
                                               {"offered_qos_profiles": qos}))
        for i in range(COUNT):
            for k, (topic, _, _, _) in enumerate(TOPICS):
                stamp = T0 + i * 20_000_000 + k * 1_000
                w.add_message(channels[k], stamp, PAYLOADS[topic][i], stamp)
        w.finish()
    entries = "".join(   # the QoS YAML is itself a double-quoted string, as rosbag2 wrote it
        f"    - topic_metadata:\n        name: {topic}\n        type: {type_name}\n"
        f"        serialization_format: cdr\n"
        f"        offered_qos_profiles: \"{qos.replace(chr(10), chr(92) + 'n')}\"\n"
        f"      message_count: {COUNT}\n"
        for topic, type_name, qos, _ in TOPICS)
    last = T0 + (COUNT - 1) * 20_000_000 + (len(TOPICS) - 1) * 1_000
    (folder / "metadata.yaml").write_text(METADATA_V4.format(
        duration=last - T0, start=T0, count=COUNT * len(TOPICS), topics=entries))
    return folder


@pytest.fixture(scope="module")
def legacy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_legacy_bag(tmp_path_factory.mktemp("compat") / "legacy")


def test_reads_v4_metadata_integer_qos_and_foxy_infinite(legacy: Path) -> None:
    with BagReader(legacy) as bag:
        assert bag.metadata is not None and bag.metadata.version == 4
        assert [f.path for f in bag.metadata.files] == ["legacy.mcap"]
        assert bag.metadata.ros_distro == ""
        assert bag.message_count == COUNT * len(TOPICS)
        assert {t: s.type for t, s in bag.topics.items()} == {t[0]: t[1] for t in TOPICS}
        assert bag.file_summaries[0].compressions == {"zstd"}
        log_qos = bag.topics["/old_log"].offered_qos_profiles[0]
        assert (log_qos.history, log_qos.reliability, log_qos.durability) == \
            ("unknown", "reliable", "transient_local")
        assert log_qos.lifespan.to_ns() == 10_000_000_000
        assert log_qos.deadline.is_infinite() and log_qos.liveliness_lease_duration.is_infinite()
        chatter = bag.topics["chatter"].offered_qos_profiles[0]
        assert chatter.durability == "volatile" and chatter.lifespan.is_infinite()
        assert all(t.type_hash == "" for t in bag.topics.values())
        got: dict[str, list[bytes]] = {}
        for m in bag.messages():
            got.setdefault(m.topic, []).append(m.data)
    for topic, _, _, _ in TOPICS:
        assert got[topic] == PAYLOADS[topic], topic
    # metadata.yaml's own copy of the QoS (a YAML string inside YAML) parses the same way
    assert parse_profiles(foxy_qos(1))[0].deadline.is_infinite()


def test_every_legacy_type_name_resolves() -> None:
    assert message_class("std_msgs/String") is String
    assert message_class("rcl_interfaces/srv/GetParameters_Event") is GetParameters.Event
    assert message_class("rcl_interfaces/srv/GetParameters_Request") is GetParameters.Request
    for bad, match in [("test_msgs/msg/NotInstalled", "test_msgs"), ("std_msgs/msg/Nope", "Nope"),
                       ("a/b/c/d", "not a pkg/msg/Type name"), ("x", "not a pkg/msg/Type name")]:
        with pytest.raises((ImportError, AttributeError), match=match):
            message_class(bad)


def test_bag_info_on_legacy_bag(legacy: Path) -> None:
    result = microdubins("bag", "info", str(legacy))
    assert result.returncode == 0, result.stderr
    assert "ROS Distro:        unknown" in result.stdout
    # as Jazzy's bag info: the service events are listed as a service, not counted as messages
    assert f"Messages:          {COUNT * (len(TOPICS) - 1)}" in result.stdout
    assert "Topic: chatter | Type: std_msgs/msg/String | Count: 5" in result.stdout
    assert ("Service information: Service: /params | Type: rcl_interfaces/srv/GetParameters | "
            f"Event Count: {COUNT} | Serialization Format: cdr") in result.stdout
    assert "zstd" in result.stdout


def test_file_without_summary_is_scanned(tmp_path: Path) -> None:
    path = tmp_path / "nosummary.mcap"
    with open(path, "wb") as stream:
        w = Writer(stream, compression=CompressionType.NONE, index_types=IndexType.NONE,
                   repeat_channels=False, repeat_schemas=False, use_chunking=False,
                   use_statistics=False, use_summary_offsets=False)
        w.start(profile="ros2", library="old")
        schema = w.register_schema("std_msgs/msg/String", "ros2msg", b"string data")
        channel = w.register_channel("/a", "cdr", schema, {"offered_qos_profiles": ""})
        for i in range(7):
            w.add_message(channel, T0 + i, serialize_message(String(data=str(i))), T0)
        w.finish()
    with BagReader(path) as bag:
        assert bag.message_count == 7 and bag.topics["/a"].message_count == 7
        assert (bag.start_ns, bag.end_ns) == (T0, T0 + 6)
        assert bag.topics["/a"].offered_qos_profiles == []
        assert [m.data for m in bag.messages()] == \
            [serialize_message(String(data=str(i))) for i in range(7)]


class Listener(PrivateNode):
    """A private-context subscriber per topic (a transient_local one for /old_log, which
    only matches if the player re-offers the recorded transient_local durability)."""

    def __init__(self) -> None:
        super().__init__("compat_listener")
        self.got: dict[str, list[Any]] = {}
        for topic, type_name, _, _ in TOPICS:
            durability = DurabilityPolicy.TRANSIENT_LOCAL if topic == "/old_log" \
                else DurabilityPolicy.VOLATILE
            qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=durability)
            name = topic if topic.startswith("/") else "/" + topic
            self.node.create_subscription(
                message_class(type_name), name,
                lambda msg, name=name: self.got.setdefault(name, []).append(msg), qos)


@pytest.mark.ros
def test_replay_legacy_bag(legacy: Path, procs) -> None:
    listener = Listener()
    try:
        proc = procs.replay(str(legacy), "--topics", "/chatter", "/old_log", "/legacy_type",
                            "/params/_service_event", "--wait-for-subscribers")
        listener.spin_while(proc, timeout=30)
        rc, _, err = stop(proc, timeout=10)
        assert rc == 0, err
        assert f"published {COUNT * len(TOPICS)} messages on {len(TOPICS)} topics" in err
        for topic, _, _, _ in TOPICS:
            name = topic if topic.startswith("/") else "/" + topic
            assert_all_same(listener.got.get(name, []), expected(topic), name)
    finally:
        listener.close()
