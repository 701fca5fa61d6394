"""Replay into a live stack (issue 23, item 8): no topic that commands the robots or feeds the
planner (``core/stack_inputs.py``: /field, goals of every kind, poses, detections, /clock, q/m
estimates, the service events of /cancel, /reset, /rendezvous) is replayed while a stack is on
the graph (a node that applies /field: it subscribes to /field and publishes /field/applied,
or a node named as one of the stack's), also when the stack appears only after playback
started; --allow-commands replays them; with nothing live (a plain /field listener, as
``microdubins echo /field``, applies nothing) every topic is replayed as before.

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
from nav_msgs.msg import Path as PathMsg
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import MagneticField
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

from helpers import wait_until
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.core.stack_inputs import is_stack_input

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parent.parent
T0 = 1_700_000_000_000_000_000
COUNT = 3   # messages per topic
#: Every kind of stack input, and two topics that are not inputs.
INPUTS: dict[str, Any] = {
    "/field": MagneticField, "/field/applied": MagneticField, "/goal_pose": PoseStamped,
    "/clicked_point": PointStamped, "/move_base_simple/goal": PoseStamped, "/robot1/goal": PointStamped,
    "/robots/goals": PoseArray, "/robots/poses": PoseArray, "/robots/poses_at_events": PoseArray,
    "/camera/detections": PoseArray, "/robots/charge_to_mass_estimate": Float64MultiArray,
    "/clock": Clock, "/cancel/_service_event": Trigger.Event, "/reset/_service_event": Trigger.Event,
    "/rendezvous/_service_event": Trigger.Event, "/pause/_service_event": SetBool.Event,
}
OTHERS: dict[str, Any] = {"/robot1/plan": PathMsg, "/chatter": String}
TOPICS = {**INPUTS, **OTHERS}
COMMANDS = sorted(INPUTS)
SKIP_LINE = "replay: not replaying"


def type_name(cls: Any) -> str:
    """'pkg/msg/Type' (or 'pkg/srv/Name_Event') of a message class."""
    package, kind = cls.__module__.split(".")[:2]
    return f"{package}/{kind}/{cls.__name__}"


def write_bag(folder: Path, first: dict[str, Any], then: dict[str, Any], gap_s: float = 0.0) -> Path:
    """COUNT messages on every topic of ``first``, then (``gap_s`` later) of ``then``, 10 ms
    apart, reliable and volatile."""
    with BagWriter(folder) as writer:
        ids = {topic: writer.add_topic(topic, type_name(cls), [QosProfile(reliability="reliable")])
               for topic, cls in {**first, **then}.items()}
        stamp = T0
        for group, gap in ((first, 0), (then, int(gap_s * 1e9))):
            stamp += gap
            for _ in range(COUNT):
                for topic, cls in group.items():
                    stamp += 10_000_000
                    writer.write(ids[topic], serialize_message(cls()), stamp, stamp)
    return folder


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """COUNT messages on every topic of TOPICS."""
    return write_bag(tmp_path_factory.mktemp("guard") / "bag", TOPICS, {})


def test_every_input_here_is_a_stack_input() -> None:
    assert all(is_stack_input(t) for t in INPUTS) and not any(is_stack_input(t) for t in OTHERS)


class LiveGraph:
    """A private rclpy context with a listener node (counting what arrives on ``topics``; with
    ``applies`` it also publishes /field/applied, so that it applies /field as a driver does) and
    optionally a node named ``extra``; a thread spins them until ``close``."""

    def __init__(self, topics: list[str], listener: str = "replay_listener",
                 extra: str | None = None, applies: bool = False) -> None:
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
        if applies:
            self.nodes[0].create_publisher(MagneticField, "/field/applied", profile)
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


def harmless(counts: dict[str, int]) -> dict[str, int]:
    """What a guarded replay delivers: COUNT on the topics that are not inputs, 0 on the rest."""
    return {topic: 0 if topic in INPUTS else COUNT for topic in counts}


@pytest.mark.slow
def test_a_node_that_applies_the_field_keeps_every_input_from_being_replayed(bag: Path, graph: Any) -> None:
    live = graph(list(TOPICS), listener="coil_driver", applies=True)   # /field in, /field/applied out
    want = harmless(live.got)
    got, lines = replay(bag, live, want, *GUARD_WAIT)
    assert got == want, lines
    (line,) = skip_lines(lines)
    assert all(topic in line for topic in COMMANDS) and not any(t in line for t in OTHERS), line
    assert "node /coil_driver applies /field" in line and "--allow-commands" in line, line
    assert "published 6 messages on 2 topics" in lines[-1], lines


@pytest.mark.slow
def test_a_node_named_simulator_keeps_every_input_from_being_replayed(bag: Path, graph: Any) -> None:
    live = graph([t for t in TOPICS if t != "/field"], extra="simulator")
    want = harmless(live.got)
    got, lines = replay(bag, live, want, *GUARD_WAIT)
    assert got == want, lines
    (line,) = skip_lines(lines)
    assert all(topic in line for topic in COMMANDS) and "node /simulator" in line, line


@pytest.mark.slow
def test_a_live_stack_gets_no_clock_from_the_clock_option(bag: Path, graph: Any) -> None:
    live = graph(["/clock", "/chatter"], extra="planner")
    want = {"/clock": 0, "/chatter": COUNT}
    got, lines = replay(bag, live, want, *GUARD_WAIT, "--clock", "50", "--topics", "/chatter")
    assert got == want, lines
    (line,) = skip_lines(lines)
    assert "/clock (--clock)" in line and "node /planner" in line, line


@pytest.mark.slow
def test_a_stack_that_starts_after_playback_began_gets_no_input(tmp_path: Path, graph: Any) -> None:
    late_bag = write_bag(tmp_path / "late", {"/chatter": String}, INPUTS, gap_s=10.0)
    observer = graph(["/chatter"], listener="replay_observer")    # not a stack node
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-m", "microdubins_ros.cli", "replay", str(late_bag),
                             "--wait-for-subscribers", "/chatter", "--discovery-wait", "1",
                             "--delay", "0.5"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert wait_until(lambda: observer.got["/chatter"] or proc.poll() is not None, 60), "no /chatter"
        assert proc.poll() is None, (observer.got, proc.communicate())
        live = graph(list(INPUTS), listener="coil_driver", applies=True)    # the stack appears now
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    lines = err.splitlines()
    assert proc.returncode == 0, err
    assert observer.got["/chatter"] == COUNT, lines
    assert live.got == {topic: 0 for topic in INPUTS}, lines
    (line,) = skip_lines(lines)
    assert all(topic in line for topic in COMMANDS) and "node /coil_driver applies /field" in line, line


@pytest.mark.slow
def test_allow_commands_replays_everything_to_a_live_driver(bag: Path, graph: Any) -> None:
    live = graph(list(TOPICS), listener="coil_driver", applies=True)
    want = {topic: COUNT for topic in TOPICS}
    got, lines = replay(bag, live, want, "--allow-commands", "--wait-for-subscribers")
    assert got == want, lines
    assert skip_lines(lines) == []


@pytest.mark.slow
def test_with_nothing_live_every_topic_is_replayed(bag: Path, graph: Any) -> None:
    # an echo-like listener: /field and the goals heard, but nothing applied (issue 22, item 3)
    live = graph(list(TOPICS), listener="echo_listener")
    want = {topic: COUNT for topic in live.got}
    got, lines = replay(bag, live, want, "--wait-for-subscribers")   # every topic has a listener
    assert got == want, lines
    assert skip_lines(lines) == []
