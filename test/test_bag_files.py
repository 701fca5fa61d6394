"""The ROS-free file layer: splitting, compression, QoS YAML, metadata.yaml, QoS rules."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.qos import QosProfile, adapt_request, dump_profiles, parse_profiles, playback_profile
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.selection import TopicSelection
from microdubins_ros.bag.writer import BagWriter

STORE = get_typestore(Stores.ROS2_JAZZY)
String = STORE.types["std_msgs/msg/String"]


def cdr_string(text: str) -> bytes:
    return bytes(STORE.serialize_cdr(String(data=text), "std_msgs/msg/String"))


def write_bag(folder: Path, n: int, gap_ns: int = 1_000_000, **kw) -> None:
    with BagWriter(folder, **kw) as w:
        a = w.add_topic("/a", "std_msgs/msg/String", [QosProfile()], "RIHS01_" + "0" * 64)
        b = w.add_topic("/b", "std_msgs/msg/String")
        for i in range(n):
            w.write(a if i % 2 == 0 else b, cdr_string(f"m{i}" + "x" * 200),
                    1_700_000_000_000_000_000 + i * gap_ns, 1_700_000_000_000_000_000 + i)


def rosbags_texts(folder: Path) -> list[str]:
    with RosbagsReader(folder) as reader:
        return [STORE.deserialize_cdr(raw, c.msgtype).data for c, _, raw in reader.messages()]


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_compression_readable_by_rosbags_and_mcap(tmp_path: Path, compression: str) -> None:
    write_bag(tmp_path / "c", 50, compression=compression, chunk_size=4096)
    texts = rosbags_texts(tmp_path / "c")
    assert [t[:3].rstrip("x") for t in texts] == [f"m{i}" for i in range(50)]
    with open(tmp_path / "c" / "c_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    expected = "" if compression == "none" else compression
    assert summary is not None and len(summary.chunk_indexes) > 1
    assert {c.compression for c in summary.chunk_indexes} == {expected}
    assert all(c.message_index_offsets for c in summary.chunk_indexes)


def test_split_by_size(tmp_path: Path) -> None:
    write_bag(tmp_path / "s", 200, max_bag_size=10_000, chunk_size=2048)
    files = sorted(p.name for p in (tmp_path / "s").glob("*.mcap"))
    assert len(files) > 3 and "s_0.mcap" in files and "s_1.mcap" in files
    meta = yaml.safe_load((tmp_path / "s" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f"s_{i}.mcap" for i in range(len(files))]
    assert sum(f["message_count"] for f in info["files"]) == 200 == info["message_count"]
    sizes = [(tmp_path / "s" / f"s_{i}.mcap").stat().st_size for i in range(len(files))]
    assert all(10_000 <= s < 20_000 for s in sizes[:-1]), sizes  # split once over the limit
    assert len(rosbags_texts(tmp_path / "s")) == 200
    with BagReader(tmp_path / "s") as bag:
        times = [m.log_time_ns for m in bag.messages()]
    assert times == sorted(times) and len(times) == 200


def test_split_by_duration(tmp_path: Path) -> None:
    write_bag(tmp_path / "d", 100, gap_ns=100_000_000, max_bag_duration_s=2.0)  # 10 s of data
    meta = yaml.safe_load((tmp_path / "d" / "metadata.yaml").read_text())
    files = meta["rosbag2_bagfile_information"]["files"]
    assert len(files) == 5
    assert all(f["duration"]["nanoseconds"] <= 2_000_000_000 for f in files)


def test_refuses_existing_folder(tmp_path: Path) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "exists").open()


def test_metadata_record_in_every_file(tmp_path: Path) -> None:
    write_bag(tmp_path / "m", 20, max_bag_size=3000)
    for path in (tmp_path / "m").glob("*.mcap"):
        with open(path, "rb") as f:
            reader = make_reader(f)
            records = list(reader.iter_metadata())
            assert reader.get_header().profile == "ros2"
        assert records and all(r.name == "rosbag2" for r in records)
        last = yaml.safe_load(records[-1].metadata["serialized_metadata"])
        assert last["version"] == 9 and last["ros_distro"] == "jazzy"
        assert "rosbag2_bagfile_information" not in last


def test_qos_yaml_is_rosbag2_v9_text() -> None:
    text = dump_profiles([QosProfile(reliability="best_effort", durability="transient_local")])
    assert text == "\n".join([
        "- history: unknown", "  depth: 0", "  reliability: best_effort",
        "  durability: transient_local", "  deadline:", "    sec: 9223372036",
        "    nsec: 854775807", "  lifespan:", "    sec: 9223372036", "    nsec: 854775807",
        "  liveliness: automatic", "  liveliness_lease_duration:", "    sec: 9223372036",
        "    nsec: 854775807", "  avoid_ros_namespace_conventions: false"])
    assert dump_profiles([]) == "[]"
    assert parse_profiles(text)[0].durability == "transient_local"


def test_qos_v8_integers_parse() -> None:
    v8 = ("- history: 3\n  depth: 0\n  reliability: 1\n  durability: 2\n  deadline:\n"
          "    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n"
          "    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n"
          "    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false")
    p = parse_profiles(v8)[0]
    assert (p.history, p.reliability, p.durability, p.liveliness) == \
        ("unknown", "reliable", "volatile", "automatic")


@pytest.mark.ros
def test_qos_enum_values_match_rclpy() -> None:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, ReliabilityPolicy

    from microdubins_ros.bag import qos
    for names, enum in [(qos.HISTORY, HistoryPolicy), (qos.RELIABILITY, ReliabilityPolicy),
                        (qos.DURABILITY, DurabilityPolicy), (qos.LIVELINESS, LivelinessPolicy)]:
        for member in enum:
            assert names[member.value] == member.name.lower()


def test_subscription_rule_all_or_nothing() -> None:
    rel_lat = QosProfile(reliability="reliable", durability="transient_local")
    be_vol = QosProfile(reliability="best_effort", durability="volatile")
    assert (adapt_request([rel_lat, rel_lat]).reliability,
            adapt_request([rel_lat, rel_lat]).durability) == ("reliable", "transient_local")
    mixed = adapt_request([rel_lat, be_vol])
    assert (mixed.reliability, mixed.durability) == ("best_effort", "volatile")
    assert playback_profile([rel_lat]).durability == "transient_local"
    assert playback_profile([rel_lat, be_vol]).reliability == "reliable"
    assert playback_profile([rel_lat, be_vol]).durability == "volatile"


def test_topic_selection() -> None:
    sel = TopicSelection(regex="^/robots/", exclude_regex="status$", topics=["field"])
    assert sel.wants("/robots/poses") and sel.wants("/field")
    assert not sel.wants("/robots/status") and not sel.wants("/other")
    every = TopicSelection(all=True, exclude_topics=["/rosout"])
    assert every.wants("/x") and not every.wants("/rosout") and not every.wants("/_hidden/x")
    with pytest.raises(BagError, match="nothing to record"):
        TopicSelection()
