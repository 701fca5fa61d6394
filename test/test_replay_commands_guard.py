"""Replay into a live stack: /field and the goal topics are not replayed while a simulator or
field driver is on the graph (a /field subscriber, or a node named ``simulator``), unless
--allow-commands is given; with nothing live every topic is replayed as before.

Self-contained: a bag written by ``BagWriter``, listener nodes in a private rclpy context spun
by a thread of this process, and ``microdubins replay`` as a child process.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from geometry_msgs.msg import PointStamped, PoseArray, PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import MagneticField

from helpers import wait_until
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.writer import BagWriter

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
T0 = 1_700_000_000_000_000_000
COUNT = 3   # messages per topic
TOPICS: dict[str, Any] = {
    "/robots/poses": PoseArray, "/field": MagneticField, "/goal_pose": PoseStamped,
    "/clicked_point": PointStamped, "/move_base_simple/goal": PoseStamped, "/robot1/goal": PointStamped,
}
COMMANDS = sorted(set(TOPICS) - {"/robots/poses"})
SKIP_LINE = "replay: not replaying"


def type_name(cls: Any) -> str:
    """'pkg/msg/Type' of a message class."""
    return f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """COUNT messages on every topic of TOPICS, 10 ms apart, reliable and volatile."""
    folder = tmp_path_factory.mktemp("guard") / "bag"
    with BagWriter(folder) as writer:
        ids = {topic: writer.add_topic(topic, type_name(cls), [QosProfile(reliability="reliable")])
               for topic, cls in TOPICS.items()}
        stamp = T0
        for _ in range(COUNT):
            for topic, cls in TOPICS.items():
                stamp += 10_000_000
                writer.write(ids[topic], serialize_message(cls()), stamp, stamp)
    return folder


class LiveGraph:
    """A private rclpy context with a listener node (counting what arrives on ``topics``) and
    optionally a node named ``extra``; a thread spins them until ``close``."""

    def __init__(self, topics: list[str], listener: str = "replay_listener",
                 extra: str | None = None) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self._rclpy = rclpy
        self.context = Context()
        rclpy.init(context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes = [rclpy.create_node(name, context=self.context) for name in [listener, extra] if name]
        self.got: dict[str, int] = {topic: 0 for topic in topics}
        profile = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        for topic in topics:
            self.nodes[0].create_subscription(TOPICS[topic], topic, self._counter(topic), profile)
        for node in self.nodes:
            self.executor.add_node(node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _counter(self, topic: str) -> Any:
        """A callback counting messages on ``topic``."""
        def callback(_msg: Any) -> None:
            self.got[topic] += 1
        return callback

    def _spin(self) -> None:
        """Spin until stopped."""
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.02)

    def close(self) -> None:
        """Stop the thread, then the nodes and the context."""
        self._stop.set()
        self._thread.join(timeout=5)
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)


@pytest.fixture
def graph() -> Iterator[Any]:
    """``graph(topics, listener=..., extra=...)`` starts a LiveGraph, closed at the test's end."""
    started: list[LiveGraph] = []

    def start(topics: list[str], **kw: Any) -> LiveGraph:
        started.append(LiveGraph(topics, **kw))
        return started[-1]
    yield start
    for g in started:
        g.close()


#: Where the guard must find the live driver: the default 3 s of discovery was too short once on a
#: loaded machine (two test suites at once): the replay process saw the listener only later.
GUARD_WAIT = ("--discovery-wait", "8")


def replay(bag: Path, live: LiveGraph, expected: dict[str, int], *extra: str) -> tuple[dict[str, int], list[str]]:
    """Run ``microdubins replay BAG EXTRA`` to its end (with its default discovery wait, 1 s missed
    the listener once in CI, and 0.5 s more before the first message: the first of three was lost
    at times while the listener's side of a match settled; what is tested here is the guard);
    (messages per topic once they are ``expected`` or 5 s passed, stderr lines)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = subprocess.run([sys.executable, "-m", "microdubins_ros.cli", "replay", str(bag), "--delay", "0.5",
                          *extra],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    wait_until(lambda: live.got == expected, 5.0)   # the listener's thread takes the last messages
    return dict(live.got), out.stderr.splitlines()


def skip_lines(lines: list[str]) -> list[str]:
    """The lines that say which topics were not replayed."""
    return [line for line in lines if line.startswith(SKIP_LINE)]


@pytest.mark.slow
def test_a_field_subscriber_keeps_field_and_goals_from_being_replayed(bag: Path, graph: Any) -> None:
    live = graph(list(TOPICS), listener="coil_driver")   # subscribes to /field: a driver
    want = {topic: COUNT if topic == "/robots/poses" else 0 for topic in TOPICS}
    got, lines = replay(bag, live, want, *GUARD_WAIT)
    assert got == want, lines
    (line,) = skip_lines(lines)
    assert all(topic in line for topic in COMMANDS) and "/robots/poses" not in line, line
    assert "coil_driver subscribes to /field" in line and "--allow-commands" in line, line


@pytest.mark.slow
def test_a_node_named_simulator_keeps_goals_from_being_replayed(bag: Path, graph: Any) -> None:
    live = graph([t for t in TOPICS if t != "/field"], extra="simulator")
    want = {topic: COUNT if topic == "/robots/poses" else 0 for topic in live.got}
    got, lines = replay(bag, live, want, *GUARD_WAIT)
    assert got == want, lines
    (line,) = skip_lines(lines)
    assert all(topic in line for topic in COMMANDS) and "node /simulator" in line, line


@pytest.mark.slow
def test_allow_commands_replays_everything_to_a_live_driver(bag: Path, graph: Any) -> None:
    live = graph(list(TOPICS), listener="coil_driver")
    want = {topic: COUNT for topic in TOPICS}
    got, lines = replay(bag, live, want, "--allow-commands")
    assert got == want, lines
    assert skip_lines(lines) == []


@pytest.mark.slow
def test_with_nothing_live_every_topic_is_replayed(bag: Path, graph: Any) -> None:
    live = graph([t for t in TOPICS if t != "/field"])   # goals heard, but nobody drives
    want = {topic: COUNT for topic in live.got}
    got, lines = replay(bag, live, want)
    assert got == want, lines
    assert skip_lines(lines) == []
