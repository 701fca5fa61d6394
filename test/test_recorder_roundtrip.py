"""Round trip: the real recorder node (a subprocess) records a test publisher's messages;
the bag is read back with mcap_ros2's decoder and with rosbags, values compared."""
from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import pytest
import rclpy  # noqa: F401  (a missing rclpy is a failed set-up, never a skip)
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

from helpers import LATCHED_TOPIC, TOPICS, Processes, assert_all_same, assert_same, latched_message, make_messages, stop

pytestmark = pytest.mark.ros

COUNT = 40


def write_params(tmp: Path, out: Path, **extra: Any) -> Path:
    topics = ", ".join(f'"{t}"' for t in [*TOPICS, LATCHED_TOPIC])
    lines = ["recorder:", "  ros__parameters:", f'    output: "{out}"',
             f"    topics: [{topics}]", "    topic_polling_interval: 0.05"]
    lines += [f"    {k}: {v}" for k, v in extra.items()]
    path = tmp / "recorder.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def record(tmp_path: Path, count: int = COUNT, **params: Any) -> tuple[Path, str]:
    """Record the test publisher with the recorder node; returns (bag, recorder log).

    The publisher exits once the recorder's status reports every message written."""
    bag = tmp_path / "run"
    params_file = write_params(tmp_path, bag, status_period=0.05, **params)
    with Processes() as procs:
        # The latched publisher starts first: the recorder must still get its message.
        pub = procs.publisher("--count", str(count), "--period", "0.005", "--until-recorded")
        rec = procs.recorder("--params-file", str(params_file))
        _, pub_err = pub.communicate(timeout=40)
        rc, _, err = stop(rec, signal.SIGINT)
        assert pub.returncode == 0, (pub_err, err)
        assert rc == 0, err
    return bag, err


def assert_published(got: dict[str, list[Any]]) -> None:
    """``got`` (decoded messages per topic) holds exactly what the test publisher sent."""
    for topic in TOPICS:
        assert_all_same(got[topic], [make_messages(i)[topic] for i in range(COUNT)], topic)
    assert len(got[LATCHED_TOPIC]) == 1
    assert_same(got[LATCHED_TOPIC][0], latched_message())


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    return record(tmp_path_factory.mktemp("roundtrip"))


def test_files_and_log(recorded: tuple[Path, str]) -> None:
    bag, log = recorded
    assert (bag / "metadata.yaml").exists() and (bag / "run_0.mcap").exists()
    assert "closed" in log and f"/robots/poses: {COUNT}" in log


def test_read_back_with_mcap_ros2(recorded: tuple[Path, str]) -> None:
    bag, _ = recorded
    got: dict[str, list[Any]] = {}
    with open(bag / "run_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        last = 0
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            assert message.log_time >= last and message.publish_time > 0
            last = message.log_time
            got.setdefault(channel.topic, []).append(decoded)
    assert_published(got)


def test_read_back_with_rosbags(recorded: tuple[Path, str]) -> None:
    bag, _ = recorded
    store = get_typestore(Stores.ROS2_JAZZY)
    got: dict[str, list[Any]] = {}
    with RosbagsReader(bag) as reader:
        assert reader.message_count == 4 * COUNT + 1
        types = {c.topic: c.msgtype for c in reader.connections}
        for topic, type_name in TOPICS.items():
            assert types[topic] == type_name
        latched_qos = [c for c in reader.connections if c.topic == LATCHED_TOPIC][0]
        assert latched_qos.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
        for conn, _, raw in reader.messages():
            got.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    assert_published(got)


def test_metadata_matches_channels(recorded: tuple[Path, str]) -> None:
    import yaml
    bag, _ = recorded
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["ros_distro"] == "jazzy" and meta["message_count"] == 4 * COUNT + 1
    with open(bag / "run_0.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.statistics.message_count == 4 * COUNT + 1
        assert summary.chunk_indexes
        channels = {c.topic: c for c in summary.channels.values()}
        records = {m.name for m in summary.metadata_indexes}
    assert records == {"rosbag2"}
    for entry in meta["topics_with_message_count"]:
        tm = entry["topic_metadata"]
        channel = channels[tm["name"]]
        assert yaml.safe_load(channel.metadata["offered_qos_profiles"]) == \
            tm["offered_qos_profiles"]
        assert channel.metadata["topic_type_hash"] == tm["type_description_hash"]
        assert tm["type_description_hash"].startswith("RIHS01_")
