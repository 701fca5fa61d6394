"""Replay to a subscriber that is already listening: every message arrives, values equal,
original gaps kept; with --clock, /clock follows bag time (the bag's own /clock is not sent)."""
from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from helpers import PrivateNode, assert_all_same, assert_same, latched_message, make_messages, stop
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.core.units import NS_PER_S, to_seconds

pytestmark = pytest.mark.ros

N = 30
GAP_NS = 20_000_000
T0 = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("replay") / "play"
    with BagWriter(folder) as w:
        poses = w.add_topic("/robots/poses", "geometry_msgs/msg/PoseArray",
                            [QosProfile(reliability="reliable", durability="volatile")])
        status = w.add_topic("/robots/status", "diagnostic_msgs/msg/DiagnosticArray",
                             [QosProfile(reliability="reliable", durability="transient_local")])
        clock = w.add_topic("/clock", "rosgraph_msgs/msg/Clock",
                            [QosProfile(reliability="best_effort")])
        w.write(status, serialize_message(latched_message()), T0, T0)
        bogus = Clock()
        bogus.clock.sec = 42
        w.write(clock, serialize_message(bogus), T0 + 1, T0)
        for i in range(N):
            w.write(poses, serialize_message(make_messages(i)["/robots/poses"]),
                    T0 + (i + 1) * GAP_NS, T0 + i)
    return folder


class Listener(PrivateNode):
    """Subscribes in this process (private context) and keeps what arrives, with times."""

    def __init__(self) -> None:
        super().__init__("replay_listener")
        self.got: dict[str, list[tuple[float, Any]]] = {}
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for topic, cls, qos in [("/robots/poses", PoseArray, reliable),
                                ("/robots/status", DiagnosticArray, latched),
                                ("/clock", Clock, QoSProfile(
                                    depth=100, reliability=ReliabilityPolicy.BEST_EFFORT))]:
            self.node.create_subscription(cls, topic, self._keep(topic), qos)

    def _keep(self, topic: str):
        def callback(msg: Any) -> None:
            self.got.setdefault(topic, []).append((time.perf_counter(), msg))
        return callback


@pytest.fixture
def listener():
    lis = Listener()
    try:
        yield lis
    finally:
        lis.close()


@pytest.fixture
def replay(listener: Listener, bag: Path, procs):
    """``replay(*extra) -> (returncode, stderr)``: play ``bag`` to ``listener``."""
    def run(*extra: str) -> tuple[int, str]:
        proc = procs.replay(str(bag), *extra)
        listener.spin_while(proc, timeout=30)
        rc, _, err = stop(proc, timeout=10)
        return rc, err
    return run


@pytest.mark.slow
def test_every_message_arrives_with_timing(listener: Listener, replay) -> None:
    # The listener starts with the player: --wait-for-subscribers waits for it to match (with the
    # default 3 s discovery wait alone, 2 of 6 loaded CI runs lost the first poses).
    rc, err = replay("--wait-for-subscribers", "/robots/poses", "/robots/status")
    assert rc == 0, err
    poses = listener.got.get("/robots/poses", [])
    assert_all_same([msg for _, msg in poses], [make_messages(i)["/robots/poses"] for i in range(N)],
                    f"poses ({err})")
    assert_same(listener.got["/robots/status"][0][1], latched_message())
    gaps = [b[0] - a[0] for a, b in zip(poses, poses[1:], strict=False)]
    # the bag's 20 ms gaps kept: the median arrival gap, and the whole span but for one late message
    assert abs(statistics.median(gaps) - to_seconds(GAP_NS)) < 0.005, gaps
    assert abs(sum(gaps) - to_seconds((N - 1) * GAP_NS)) < 0.25, gaps
    assert "/clock" in listener.got   # without --clock the bag's /clock is replayed as data
    assert listener.got["/clock"][0][1].clock.sec == 42


@pytest.mark.slow
def test_clock_from_bag_time(listener: Listener, replay) -> None:
    rc, err = replay("--clock", "100", "--rate", "2", "--topics",
                     "/robots/poses", "/clock", "--wait-for-subscribers", "/robots/poses")
    assert rc == 0, err
    assert len(listener.got.get("/robots/poses", [])) == N
    clocks = [m.clock.sec * NS_PER_S + m.clock.nanosec for _, m in listener.got.get("/clock", [])]
    assert len(clocks) >= 5, clocks
    assert all(c != 42 * NS_PER_S for c in clocks)
    assert clocks == sorted(clocks)
    assert T0 <= clocks[0] and clocks[-1] <= T0 + (N + 10) * GAP_NS
    # rate 2 halves the gaps: bag time runs at twice the wall time of arrival.  The median of the
    # pairwise slopes (Theil-Sen), as a few arrivals delayed on a loaded machine would skew the span.
    from scipy.stats import theilslopes
    poses = listener.got["/robots/poses"]
    wall = [t for t, _ in poses]
    bag_s = [to_seconds(k * GAP_NS) for k in range(len(poses))]
    slope = theilslopes(bag_s, wall)[0]
    assert abs(slope - 2.0) < 0.3, (slope, wall)
