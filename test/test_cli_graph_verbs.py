"""ros2's verbs against a small graph of our own (issue 22, item 5): ``topic pub``, ``topic hz``,
``topic info -v``, ``topic list``, ``service call`` (with and without TYPE), ``service list``,
``service type``, ``node list``, ``node info``, and their bad input once the graph is asked.

One private-context node (``md_verbs_graph``) spun by a thread: it publishes /md_verbs/chatter
(reliable, depth 7) every 50 ms and a latched /md_verbs/latched once, subscribes to /md_verbs/in
(counting) and best effort to /md_verbs/latched, and serves /md_verbs/set (std_srvs/SetBool).
Every command line runs once, all of them concurrently (a module fixture); each test checks one.
"""
from __future__ import annotations

import re
import threading
from collections.abc import Iterator
from typing import Any

import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import SetBool

from helpers import PrivateNode, microdubins_many, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NS = "/md_verbs"
WAIT = "8"       # discovery seconds (a shared machine, a dozen tools starting at once)
RATE_HZ = 20.0
COMMANDS: dict[str, tuple[str, ...]] = {
    "pub": ("topic", "pub", f"{NS}/in", "std_msgs/msg/String", "{data: hi}", "-t", "3", "-r", "20",
            "--max-wait-time-secs", "30", "--qos-durability", "transient_local", "--qos-depth", "10"),
    "hz": ("topic", "hz", f"{NS}/chatter", "--duration", "5", "--wait", WAIT),
    "info": ("topic", "info", "-v", f"{NS}/latched", "--wait", WAIT),
    "info_plain": ("topic", "info", f"{NS}/latched", "--wait", WAIT),
    "list": ("topic", "list", "-t", "--wait", WAIT),
    "call_graph_type": ("service", "call", f"{NS}/set", "{data: true}", "--wait", WAIT),
    "call_typed": ("service", "call", f"{NS}/set", "std_srvs/srv/SetBool", "--wait", WAIT),
    "service_list": ("service", "list", "-t", "--wait", WAIT),
    "service_type": ("service", "type", f"{NS}/set", "--wait", WAIT),
    "node_list": ("node", "list", "--wait", WAIT),
    "node_info": ("node", "info", "/md_verbs_graph", "--wait", WAIT),
    "unknown_service": ("service", "call", f"{NS}/nope", "--wait", "2"),
    "bad_field_graph_type": ("service", "call", f"{NS}/set", "{nope: 1}", "--wait", WAIT),
    "unknown_topic": ("topic", "info", f"{NS}/nope", "--wait", "2"),
    "unknown_hz_topic": ("topic", "hz", f"{NS}/nope", "--wait", "2"),
    "unknown_node": ("node", "info", "/md_verbs_nobody", "--wait", "2"),
    "bad_topic_name": ("topic", "pub", "not a name", "std_msgs/msg/String", "--once"),
}


class Graph:
    """The test graph (see the module doc), spun by a thread until ``close``."""

    def __init__(self) -> None:
        self.private = PrivateNode("md_verbs_graph")
        node = self.private.node
        self.received: list[str] = []
        self.chatter = node.create_publisher(String, f"{NS}/chatter",
                                             QoSProfile(depth=7, reliability=ReliabilityPolicy.RELIABLE))
        latched = node.create_publisher(String, f"{NS}/latched", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        latched.publish(String(data="once"))
        node.create_subscription(String, f"{NS}/latched", lambda _m: None,
                                 QoSProfile(depth=3, reliability=ReliabilityPolicy.BEST_EFFORT))
        # transient local (as the tool's publisher here): a reader whose side of the match comes
        # after the tool's first message still gets all three
        node.create_subscription(String, f"{NS}/in", lambda m: self.received.append(m.data),
                                 QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                                            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        node.create_service(SetBool, f"{NS}/set", self._set)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    @staticmethod
    def _set(request: Any, response: Any) -> Any:
        response.success, response.message = bool(request.data), f"set to {request.data}"
        return response

    def _spin(self) -> None:
        """Serve and publish /md_verbs/chatter at RATE_HZ until stopped."""
        import time
        next_at = time.monotonic()
        while not self._stop.is_set():
            self.private.executor.spin_once(timeout_sec=0.005)
            if time.monotonic() >= next_at:
                self.chatter.publish(String(data="tick"))
                next_at += 1.0 / RATE_HZ

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        self.private.executor.shutdown()
        self.private.node.destroy_node()
        self.private.context.try_shutdown()


@pytest.fixture(scope="module")
def graph() -> Iterator[Graph]:
    g = Graph()
    try:
        yield g
    finally:
        g.close()


@pytest.fixture(scope="module")
def out(graph: Graph) -> dict[str, Any]:
    """Every command line of COMMANDS, run concurrently against the graph: name -> result."""
    results = microdubins_many(*COMMANDS.values(), timeout=90, workers=8)
    return dict(zip(COMMANDS, results, strict=True))


def ok(r: Any) -> str:
    assert r.returncode == 0 and "Traceback" not in r.stderr, (r.returncode, r.stdout, r.stderr)
    return str(r.stdout)


def one_line(r: Any, words: str) -> None:
    """Exit 2, one line on stderr containing ``words``, no traceback."""
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and words in lines[0], (r.returncode, r.stderr)


def test_topic_pub_publishes_n_messages_and_prints_them(graph: Graph, out: dict[str, Any]) -> None:
    text = ok(out["pub"])
    waiting, _, text = text.rpartition("publisher: beginning loop\n")    # ros2: wait for a subscription
    assert set(waiting.splitlines()) <= {"Waiting for at least 1 matching subscription(s)..."}, waiting
    assert text.startswith("publishing #1: "), text
    assert "publishing #3: std_msgs.msg.String(data='hi')\n" in text and "publishing #4" not in text, text
    assert wait_until(lambda: len(graph.received) >= 3, 10), graph.received
    assert graph.received == ["hi"] * 3


def test_topic_hz_prints_ros2s_rate_lines(out: dict[str, Any]) -> None:
    text = ok(out["hz"])
    reports = re.findall(r"^average rate: (\d+\.\d{3})\n\tmin: \d+\.\d{3}s max: \d+\.\d{3}s "
                         r"std dev: \d+\.\d{5}s window: (\d+)$", text, re.MULTILINE)
    assert reports, text
    rate, window = float(reports[-1][0]), int(reports[-1][1])
    assert 0.5 * RATE_HZ < rate < 1.5 * RATE_HZ and window >= 10, text   # 20 Hz from a test thread


def test_topic_info_verbose_shows_every_endpoints_qos(out: dict[str, Any]) -> None:
    text = ok(out["info"])
    head = "Type: std_msgs/msg/String\n\nPublisher count: 1\n\nNode name: md_verbs_graph\n"
    assert text.startswith(head), text
    publisher, subscription = text.split("Subscription count: 1\n\n")
    # DDS discovery does not carry history and depth: another process's endpoint shows UNKNOWN
    # (ros2 topic info -v prints the same)
    for block, kind, reliability, history, durability in (
            (publisher, "PUBLISHER", "RELIABLE", "UNKNOWN", "TRANSIENT_LOCAL"),
            (subscription, "SUBSCRIPTION", "BEST_EFFORT", "UNKNOWN", "VOLATILE")):
        assert f"Endpoint type: {kind}\n" in block and "Node namespace: /\n" in block, block
        assert re.search(r"^GID: [0-9a-f]{2}(\.[0-9a-f]{2})+$", block, re.MULTILINE), block
        for line in (f"  Reliability: {reliability}", f"  History (Depth): {history}",
                     f"  Durability: {durability}", "  Lifespan: ", "  Deadline: ",
                     "  Liveliness: AUTOMATIC", "  Liveliness lease duration: "):
            assert f"\n{line}" in block, (line, block)
    assert ok(out["info_plain"]) == "Type: std_msgs/msg/String\nPublisher count: 1\nSubscription count: 1\n"


def test_topic_list_is_topics(out: dict[str, Any]) -> None:
    assert f"{NS}/chatter [std_msgs/msg/String]" in ok(out["list"]).splitlines()


def test_service_call_finds_the_type_on_the_graph(out: dict[str, Any]) -> None:
    text = ok(out["call_graph_type"])
    assert "requester: making request: std_srvs.srv.SetBool_Request(data=True)\n\n" in text, text
    assert "response:\nstd_srvs.srv.SetBool_Response(success=True, message='set to True')\n" in text, text
    text = ok(out["call_typed"])
    assert "response:\nstd_srvs.srv.SetBool_Response(success=False, message='set to False')\n" in text, text


def test_service_list_and_type(out: dict[str, Any]) -> None:
    services = ok(out["service_list"]).splitlines()
    assert f"{NS}/set [std_srvs/srv/SetBool]" in services, services
    assert not any(s.startswith("/microdubins_service_list/") for s in services), services   # its own
    assert ok(out["service_type"]) == "std_srvs/srv/SetBool\n"


def test_node_list_and_info(out: dict[str, Any]) -> None:
    names = ok(out["node_list"]).splitlines()
    assert "/md_verbs_graph" in names and "/microdubins_node_list" not in names, names
    assert names == sorted(names)
    text = ok(out["node_info"])
    assert text.startswith("/md_verbs_graph\n  Subscribers:\n"), text
    servers = text.split("  Service Servers:\n")[1].split("  Service Clients:")[0]
    assert f"    {NS}/set: std_srvs/srv/SetBool\n" in servers, text
    assert f"    {NS}/chatter: std_msgs/msg/String\n" in text.split("  Publishers:\n")[1], text


def test_bad_input_on_the_graph_is_one_line_exit_2(out: dict[str, Any]) -> None:
    one_line(out["unknown_service"], f"unknown service {NS}/nope")
    one_line(out["bad_field_graph_type"], "std_srvs/srv/SetBool_Request has no field 'nope'")
    one_line(out["unknown_topic"], f"unknown topic '{NS}/nope'")
    one_line(out["unknown_hz_topic"], f"topic {NS}/nope not found")
    one_line(out["unknown_node"], "unable to find node '/md_verbs_nobody'")
    one_line(out["bad_topic_name"], "invalid topic name: 'not a name'")
