"""The recorder's rosbag2 services (issue 22 item 4): ``--snapshot-mode`` with its ring buffer and
``~/snapshot``, and ``~/split_bagfile``. One probe node for the module, a recorder per test."""
from __future__ import annotations

import signal
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from std_msgs.msg import String
from std_srvs.srv import Trigger

from helpers import PYTHON, PrivateNode, Processes, stop
from microdubins_ros.bag.metadata import read_metadata_file
from microdubins_ros.bag.reader import BagReader

pytestmark = pytest.mark.ros

TOPIC = "/bagparity/chatter"
PAYLOAD = 100          # characters: each message is 4 + 4 + 101 bytes of CDR (112 as DDS pads it)
SIZE = 112


@pytest.fixture(scope="module")
def probe() -> Iterator[PrivateNode]:
    node = PrivateNode("bagparity_probe")
    node.pub = node.node.create_publisher(String, TOPIC, 100)  # type: ignore[attr-defined]
    yield node
    node.close()


def call(probe: PrivateNode, service: str) -> Any:
    client = probe.node.create_client(Trigger, service)
    try:
        assert probe.spin_until(lambda: client.service_is_ready(), 20.0), f"no {service}"
        future = client.call_async(Trigger.Request())
        assert probe.spin_until(future.done, 20.0), f"{service} did not answer"
        return future.result()
    finally:
        probe.node.destroy_client(client)


def publish(probe: PrivateNode, first: int, count: int) -> None:
    for k in range(first, first + count):
        probe.pub.publish(String(data=f"{k:0{PAYLOAD}d}"))  # type: ignore[attr-defined]


def record(procs: Processes, bag: Path, node: str, *flags: str) -> Any:
    return procs.start([PYTHON, "-m", "microdubins_ros.cli", "record", "-o", str(bag), "--topics", TOPIC,
                        "--node-name", node, "-p", "20", *flags])


def subscribed(probe: PrivateNode, node: str) -> bool:
    """The recorder ``node`` subscribes to TOPIC and our publisher matched every subscriber."""
    def matched() -> bool:
        infos = probe.node.get_subscriptions_info_by_topic(TOPIC)
        return any(i.node_name == node for i in infos) and \
            probe.pub.get_subscription_count() >= len(infos)  # type: ignore[attr-defined]
    return bool(probe.spin_until(matched, 20.0))


def taken(probe: PrivateNode, counts: Any, n: int) -> bool:
    return bool(probe.spin_until(lambda: counts().get(TOPIC, 0) >= n, 20.0))


def values(bag: Path) -> list[int]:
    from rclpy.serialization import deserialize_message
    with BagReader(bag) as reader:
        return [int(deserialize_message(m.data, String).data) for m in reader.messages()]


@pytest.mark.slow
def test_snapshot_mode_writes_nothing_until_snapshot_then_the_ring_buffer(probe: PrivateNode,
                                                                         tmp_path: Path) -> None:
    bag = tmp_path / "snap"
    with Processes() as procs:
        rec = record(procs, bag, "snaprec", "--snapshot-mode", "--max-cache-size", str(10 * SIZE))
        counts = probe.recorder_written("snaprec")
        assert subscribed(probe, "snaprec")
        publish(probe, 0, 30)
        assert taken(probe, counts, 30), stop(rec)
        answer = call(probe, "/snaprec/snapshot")
        assert answer.success and answer.message.startswith("wrote 10 messages"), answer
        publish(probe, 30, 5)                              # buffered again, never snapshotted
        assert taken(probe, counts, 35), stop(rec)
        status, _, err = stop(rec, signal.SIGINT)
    assert status == 0, err
    assert values(bag) == list(range(20, 30))            # the last 10 (the buffer's bytes), in order
    assert "5 still buffered" in err


def test_snapshot_mode_without_a_bound_exits_2_in_one_line(tmp_path: Path) -> None:
    with Processes() as procs:
        bad = record(procs, tmp_path / "bad", "badrec", "--snapshot-mode", "--max-cache-size", "0")
        status, _, err = stop(bad, 0)
        assert status == 2 and len(err.strip().splitlines()) == 1 and "--max-cache-size" in err, err
        assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_split_bagfile_closes_the_file_and_metadata_lists_both(probe: PrivateNode, tmp_path: Path) -> None:
    bag = tmp_path / "split"
    with Processes() as procs:
        rec = record(procs, bag, "splitrec")
        counts = probe.recorder_written("splitrec")
        assert subscribed(probe, "splitrec")
        publish(probe, 0, 5)
        assert taken(probe, counts, 5), stop(rec)
        answer = call(probe, "/splitrec/split_bagfile")
        assert answer.success and answer.message == "now writing split_1.mcap", answer
        with BagReader(bag / "split_0.mcap") as first:    # finished: summary and closing magic
            assert first.message_count == 5
        names = {name for name, _ in probe.node.get_service_names_and_types()}
        assert "/splitrec/snapshot" not in names          # only in snapshot mode, as rosbag2
        publish(probe, 5, 3)
        assert taken(probe, counts, 8), stop(rec)
        status, _, err = stop(rec, signal.SIGINT)
    assert status == 0, err
    meta = read_metadata_file(bag)
    assert [(f.path, f.message_count) for f in meta.files] == [("split_0.mcap", 5), ("split_1.mcap", 3)]
    assert values(bag) == list(range(8))
