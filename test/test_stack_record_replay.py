"""A run of the stack recorded by the recorder node, read back and replayed (real processes).

The stack (simulator, planner, recorder) executes the paper's goal while a collector node in
the test subscribes to the same topics.  The bag is read with mcap_ros2's decoder and with
rosbags: every message the collector saw on the reliable topics is in the bag, in order,
with equal decoded values.  Then, with every node stopped (planner off), the bag is replayed
and a listener checks /robots/poses message by message against the recorded run.
"""
from __future__ import annotations

import math
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from nav_msgs.msg import Path as PathMsg
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import MagneticField

from helpers import PrivateNode, assert_all_same, assert_same, header_ns, ready_stack, stack_config, stop, wait_until
from microdubins_ros.commands.demo import STATUS_PERIOD, wait_recording
from microdubins_ros.core.units import to_ns
from microdubins_ros.nodes import qos
from microdubins_ros.nodes.spinning import spin_while

pytestmark = pytest.mark.ros

#: Reliable topics of the stack: the bag must hold every message the collector received.
RELIABLE = {"/field": (MagneticField, qos.FIELD), "/field/applied": (MagneticField, qos.EVENTS),
            "/robots/poses_at_events": (PoseArray, qos.EVENTS),
            "/diagnostics": (DiagnosticArray, qos.DIAGNOSTICS),
            "/robot1/goal": (PointStamped, qos.GOAL), "/robot1/plan": (PathMsg, qos.PLAN)}
POSES = "/robots/poses"
#: Best effort like the publisher, with a history deep enough for a starved test process.
POSES_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


class Collector(PrivateNode):
    """Raw subscriptions in a private context, spun by a thread; keeps the bytes received
    while ``on`` is set."""

    def __init__(self, name: str, topics: dict[str, tuple[type, Any]]) -> None:
        super().__init__(name)
        self.types = {topic: cls for topic, (cls, _) in topics.items()}
        self.got: dict[str, list[bytes]] = {topic: [] for topic in topics}
        self.on = threading.Event()
        for topic, (cls, profile) in topics.items():
            self.node.create_subscription(cls, topic, self._keep(topic), profile, raw=True)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _keep(self, topic: str):
        def callback(data: bytes) -> None:
            if self.on.is_set():
                self.got[topic].append(bytes(data))
        return callback

    def _spin(self) -> None:
        spin_while(self.executor, self.context.ok, 0.02, "test collector")

    def decoded(self, topic: str) -> list[Any]:
        return [deserialize_message(raw, self.types[topic]) for raw in self.got[topic]]

    def close(self) -> None:
        rclpy.try_shutdown(context=self.context)   # ends the spinning thread first
        self._thread.join(timeout=2.0)
        super().close()


def contiguous_in(part: list[Any], whole: list[Any], topic: str) -> None:
    """``part`` occurs in ``whole`` as one unbroken run (the collector may start and stop
    inside the recording, never skip a message in the middle), values equal."""
    assert part, f"the collector received nothing on {topic}"
    # several messages may share a stamp (e.g. two status changes within one clock tick)
    starts = [i for i, m in enumerate(whole) if header_ns(m) == header_ns(part[0])]
    assert starts, f"{topic}: first collected message (stamp {header_ns(part[0])}) is not in the bag"
    failure: object = "the bag ends before the collected messages do"
    for i in starts:
        if len(whole) - i < len(part):
            continue
        try:
            for k, msg in enumerate(part):
                assert_same(whole[i + k], msg, f"{topic}[{k}]")
            return
        except AssertionError as exc:
            failure = exc
    raise AssertionError(f"{topic}: the {len(part)} collected messages are not one run of the "
                         f"bag's {len(whole)}: {failure}")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """Record the paper's goal (4, 4) with the stack; the bag and what the collector saw."""
    tmp = tmp_path_factory.mktemp("stack_bag")
    bag = tmp / "run"
    cfg = stack_config(nodes={"recorder": {"enabled": True}})
    cfg["recorder"] = {"ros__parameters": {"output": str(bag), "all": True,  # as the demo runs it
                                           "topic_polling_interval": 0.05,
                                           "status_period": STATUS_PERIOD}}
    with ready_stack(cfg, tmp, "test_record") as (stack, client):
        # joins once the stack is up: a participant older than the nodes' may go unseen for ~3 s
        collector = Collector("test_collector", {**RELIABLE, POSES: (PoseArray, POSES_QOS)})
        try:
            wait_recording(client, "robot1", 20)
            goal_pub = client.goal_publisher("robot1")  # matched: planner, recorder, collector
            assert wait_until(lambda: all(collector.node.count_publishers(t) for t in RELIABLE)
                              and goal_pub.get_subscription_count() >= 3, 10), stack.log()
            collector.on.set()
            gid = client.send_goal(4.0, 4.0, "robot1")
            verdict = client.verdict(gid, 30)
            assert verdict is not None and verdict["state"] == "arrived", (verdict, stack.log())
            t_end = to_ns(float(verdict["t_end"]))
            assert client.wait_for(lambda: client.poses.stamp_ns > t_end + 200_000_000, 10)
            collector.on.clear()   # what the collector has is a run within what the recorder gets:
            time.sleep(1.0)        # the recorder takes its in-flight messages (a loaded machine's lag)
            assert stack.interrupt(10) == 0, stack.log()
            log = stack.log()
        finally:
            collector.close()
    assert (bag / "metadata.yaml").is_file(), log
    return {"bag": bag, "verdict": verdict, "collected": {t: collector.decoded(t) for t in collector.got},
            "log": log}


def read_mcap_ros2(bag: Path) -> dict[str, list[Any]]:
    got: dict[str, list[Any]] = {}
    last = 0
    for file in sorted(bag.glob("*.mcap")):
        with open(file, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            for _schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
                assert message.log_time >= last and message.log_time > 0
                last = message.log_time
                got.setdefault(channel.topic, []).append(decoded)
    return got


def read_rosbags(bag: Path) -> dict[str, list[Any]]:
    store = get_typestore(Stores.ROS2_JAZZY)
    got: dict[str, list[Any]] = {}
    with RosbagsReader(bag) as reader:
        for conn, _, raw in reader.messages():
            got.setdefault(conn.topic, []).append(store.deserialize_cdr(raw, conn.msgtype))
    return got


@pytest.mark.parametrize("reader", [read_mcap_ros2, read_rosbags], ids=["mcap_ros2", "rosbags"])
def test_the_bag_holds_every_message_of_the_run_in_order(run: dict[str, Any], reader) -> None:
    recorded = reader(run["bag"])
    collected = run["collected"]
    for topic in RELIABLE:
        contiguous_in(collected[topic], recorded.get(topic, []), topic)
    # the run itself: six arcs, then field off; the goal the test sent
    signs = [math.copysign(1, m.magnetic_field.z) if m.magnetic_field.z else 0
             for m in recorded["/field/applied"]]
    assert signs[-7:] == [1, -1, 1, -1, 1, -1, 0]
    assert [(g.point.x, g.point.y) for g in recorded["/robot1/goal"]] == [(4.0, 4.0)]
    # best-effort poses: in stamp order, and what the collector got is in the bag, unchanged
    poses = recorded[POSES]
    stamps = [header_ns(m) for m in poses]
    assert stamps == sorted(stamps)  # (a field change may repeat a tick's instant)
    by_stamp = dict(zip(stamps, poses, strict=True))
    seen = [m for m in collected[POSES] if header_ns(m) in by_stamp]
    assert len(seen) >= 0.95 * len(collected[POSES]), (len(seen), len(collected[POSES]))
    for k, msg in enumerate(seen):
        assert_same(by_stamp[header_ns(msg)], msg, f"{POSES}[{k}]")
    last = poses[-1].poses[0].position
    assert math.hypot(last.x - 4.0, last.y - 4.0) < 1e-6


@pytest.mark.slow
def test_replay_with_the_stack_off_reproduces_the_robot_states(run: dict[str, Any], procs) -> None:
    recorded = read_mcap_ros2(run["bag"])
    listener = Collector("test_replay_listener", {POSES: (PoseArray, POSES_QOS),
                                                  "/robots/poses_at_events": RELIABLE["/robots/poses_at_events"]})
    listener.on.set()
    try:
        proc = procs.replay(str(run["bag"]), "--topics", POSES, "/robots/poses_at_events",
                            "--wait-for-subscribers", POSES, "/robots/poses_at_events")
        try:
            out, err = proc.communicate(timeout=60)   # plays to the end and exits
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            rc, _, err = stop(proc, signal.SIGINT)
        wait_until(lambda: all(len(listener.got[t]) >= len(recorded[t]) for t in listener.got), 5)
    finally:
        listener.close()
    assert rc == 0, err
    for topic in (POSES, "/robots/poses_at_events"):
        # (the rclpy messages, those replayed, second: their fields lead)
        assert_all_same(recorded[topic], listener.decoded(topic), topic)
