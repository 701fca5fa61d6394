"""Every published topic reaches the subscribers ROS users write, as the reference promises.

One stack for the module (the bundled launch config, recorder enabled).  For every topic the
reference tables (docs/ros-interface.md, docs/recording.md) list as published, two
subscriptions: the tutorial default (``create_subscription(T, topic, cb, 10)``: reliable,
volatile, keep_last 10, as RViz's displays) and ``qos_profile_sensor_data`` (best effort).  A
goal makes the planner and the simulator publish everything once.  The table's QoS cell says
what must happen: a best-effort publisher (only ``/clock``) gives the tutorial subscriber
nothing and an "incompatible QoS" event naming RELIABILITY; every other topic reaches both.
The offered reliability and durability seen in the graph are the table's too.
"""
from __future__ import annotations

import dataclasses
import importlib
import io
import threading
from collections.abc import Callable
from typing import Any

import pytest
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import DurabilityPolicy, QoSPolicyKind, ReliabilityPolicy, qos_profile_sensor_data
from test_docs_reference import read_tables, ticked

import helpers
from microdubins_ros.launch import Launcher, load_config
from microdubins_ros.nodes import qos
from microdubins_ros.nodes.client import StackClient

TIMEOUT = 30.0
NODES = ("simulator", "planner", "recorder")
ROBOTS = load_config().node_params("simulator")["robot_names"]
#: The two subscribers: the tutorial default (a depth) and sensor data.
SUBSCRIBERS = {"tutorial": 10, "sensor_data": qos_profile_sensor_data}


def published() -> dict[str, tuple[str, str]]:
    """{topic: (type, QoS cell)} of every ``pub`` row of the reference tables (``same`` resolved,
    ``<name>`` expanded over the bundled config's robots)."""
    out: dict[str, tuple[str, str]] = {}
    tables = read_tables()
    for node in NODES:
        previous = ""
        for row in tables.get((node, "Topic"), []):
            cell = previous if row["QoS"].strip() == "same" else row["QoS"]
            previous = cell
            if row["Dir"] != "pub" or row["Topic"].strip("`").endswith("/_service_event"):
                continue  # (a service's events come only when it is called: test_stack_planner_verdicts)
            (type_,) = ticked(row["Type"])
            for name in (n for n in ticked(row["Topic"]) if n.startswith("/")):
                for topic in ([name.replace("<name>", r) for r in ROBOTS] if "<name>" in name else [name]):
                    out[topic] = (type_, cell)
    return out


PUBLISHED = published()


def promises_reliable(cell: str) -> bool:
    """The QoS cell says reliable (else it must say best effort)."""
    assert ("best effort" in cell) != cell.startswith("reliable"), f"QoS cell names no reliability: {cell!r}"
    return cell.startswith("reliable")


def message_class(type_name: str):
    package, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.msg"), name)


class Probe:
    """Two subscriptions per topic; counts what each receives and the incompatible-QoS events."""

    def __init__(self, node) -> None:
        self.node = node
        self.lock = threading.Lock()
        self.got: dict[tuple[str, str], int] = {}
        self.incompatible: dict[tuple[str, str], list[Any]] = {}
        self.subs: dict[tuple[str, str], Any] = {}
        for topic, (type_, _) in PUBLISHED.items():
            for kind, profile in SUBSCRIBERS.items():
                key = (topic, kind)
                self.got[key], self.incompatible[key] = 0, []
                self.subs[key] = node.create_subscription(
                    message_class(type_), topic, lambda _m, k=key: self._count(k), profile,
                    event_callbacks=SubscriptionEventCallbacks(
                        incompatible_qos=lambda e, k=key: self._incompatible(k, e)))

    def _count(self, key) -> None:
        with self.lock:
            self.got[key] += 1

    def _incompatible(self, key, event) -> None:
        with self.lock:
            self.incompatible[key].append(event.last_policy_kind)

    def count(self, key) -> int:
        with self.lock:
            return self.got[key]


def wait_until(condition: Callable[[], Any], timeout: float = TIMEOUT) -> Any:
    """``helpers.wait_until`` with this module's deadline."""
    return helpers.wait_until(condition, timeout)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """The stack, the probe's subscriptions matched, one goal planned and driven to the end."""
    config = load_config()
    params = dict(config.params)
    recorder = dict(params.get("recorder", {}).get("ros__parameters", {}))
    recorder.update(output=str(tmp_path_factory.mktemp("qos_matching") / "bag"), topics=["/clock"])
    params["recorder"] = {"ros__parameters": recorder}
    nodes = tuple(dataclasses.replace(n, enabled=True) if n.name == "recorder" else n for n in config.nodes)
    config = dataclasses.replace(config, nodes=nodes, params=params)
    log = io.StringIO()
    launcher = Launcher(config, out=log)
    runner = threading.Thread(target=launcher.run, name="launcher", daemon=True)
    client = None
    try:
        launcher.start()
        runner.start()
        client = StackClient("qos_matching_probe", use_sim_time=True)
        probe = Probe(client.node)
        assert client.wait_ready(TIMEOUT), f"the stack did not come up\n{log.getvalue()}"
        # every subscription that should match has matched a publisher before the goal goes out
        # (or the deadline passed: the tests then name the topics that did not match)
        should = [k for k in probe.subs if k[1] == "sensor_data" or promises_reliable(PUBLISHED[k[0]][1])]
        wait_until(lambda: all(probe.subs[k].get_publisher_count() > 0 for k in should))
        goal = client.send_goal(4.0, 4.0, robot=ROBOTS[0])
        verdict = client.verdict(goal, TIMEOUT)
        assert verdict is not None and verdict["state"] == "arrived", f"{verdict}\n{log.getvalue()}"
        yield probe, client, log
    finally:
        if client is not None:
            client.close()
        launcher.request_stop()
        if runner.ident is None:
            launcher.stop()
        runner.join(timeout=config.stop_timeout + 5.0)
        assert not runner.is_alive(), "the launcher did not stop"


def test_the_tables_list_the_state_topics_and_clock():
    assert {"/clock", "/robots/poses", *(f"/{r}/pose" for r in ROBOTS)} <= set(PUBLISHED)
    assert [t for t, (_, cell) in PUBLISHED.items() if not promises_reliable(cell)] == ["/clock"]
    # the profiles behind the cells: state reliable, keep_last, small depth; /clock as ClockQoS
    assert qos.STATE.reliability == ReliabilityPolicy.RELIABLE and qos.STATE.depth == 5
    assert f"depth {qos.STATE.depth}" in PUBLISHED["/robots/poses"][1]
    assert qos.CLOCK.reliability == ReliabilityPolicy.BEST_EFFORT and qos.CLOCK.depth == 1


@pytest.mark.ros
@pytest.mark.parametrize("topic", sorted(PUBLISHED))
def test_offered_qos_is_what_the_table_says(run, topic):
    probe, client, log = run
    infos = wait_until(lambda: client.node.get_publishers_info_by_topic(topic))
    assert infos, f"no publisher of {topic}"
    cell = PUBLISHED[topic][1]
    want_rel = ReliabilityPolicy.RELIABLE if promises_reliable(cell) else ReliabilityPolicy.BEST_EFFORT
    want_dur = DurabilityPolicy.TRANSIENT_LOCAL if "transient local" in cell else DurabilityPolicy.VOLATILE
    for info in infos:
        assert (info.qos_profile.reliability, info.qos_profile.durability) == (want_rel, want_dur), (
            f"{topic} from {info.node_name}: offered {info.qos_profile.reliability.name}, "
            f"{info.qos_profile.durability.name}; the table says {cell!r}")


@pytest.mark.ros
@pytest.mark.parametrize("kind", sorted(SUBSCRIBERS))
@pytest.mark.parametrize("topic", sorted(PUBLISHED))
def test_subscriber_receives_what_the_table_promises(run, topic, kind):
    probe, client, log = run
    key = (topic, kind)
    if kind == "sensor_data" or promises_reliable(PUBLISHED[topic][1]):
        assert wait_until(lambda: probe.count(key) > 0), f"{kind} subscriber got nothing on {topic}\n{log.getvalue()}"
        assert probe.subs[key].get_publisher_count() >= 1
        assert not probe.incompatible[key], f"{topic} {kind}: incompatible QoS {probe.incompatible[key]}"
    else:
        # best effort offered: the tutorial (reliable) subscriber is refused, and says why
        other = (topic, "sensor_data")
        assert wait_until(lambda: probe.count(other) > 0), f"no {topic} at all"
        assert wait_until(lambda: probe.incompatible[key]), f"{topic}: no incompatible-QoS event for {kind}"
        assert QoSPolicyKind.RELIABILITY in probe.incompatible[key]
        assert probe.count(key) == 0 and probe.subs[key].get_publisher_count() == 0
