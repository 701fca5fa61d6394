"""``core/stack_inputs.py`` (what the replay guard keeps from a live stack) against the nodes:
every topic the simulator, planner, tracker bridge and field driver subscribe to, and every
service they serve, is a stack input; and every listed input topic is one some node subscribes
to (or says why not).

The four nodes are built in one child process with ``use_sim_time`` (so /clock is subscribed,
as in the launch configs), the field driver configured on a pty, and their endpoints read from
the node objects."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from helpers import PYTHON, ROOT, ros_env
from microdubins_ros.core.stack_inputs import INPUT_SERVICES, INPUT_TOPICS, STACK_NODES, is_stack_input

#: Listed although no node subscribes to it by default (the planner's goal_topic may name it).
NOT_SUBSCRIBED_BY_DEFAULT = {"/move_base_simple/goal"}

ENDPOINTS = """
import json, os, rclpy
master, slave = os.openpty()      # the field driver's "amplifier": configure opens it
rclpy.init(args=["--ros-args", "-p", "use_sim_time:=true", "-p", "autostart:=false",
                 "-p", f"port:={os.ttyname(slave)}"])
from microdubins_ros.nodes.field_driver import FieldDriver
from microdubins_ros.nodes.planner import Planner
from microdubins_ros.nodes.simulator import Simulator
from microdubins_ros.nodes.tracker_bridge import TrackerBridge
out = {}
for cls in (Simulator, Planner, TrackerBridge, FieldDriver):
    node = cls()
    if cls is FieldDriver:
        node.trigger_configure()  # it subscribes to /field once configured
    out[node.get_name()] = {"subs": sorted({s.topic_name for s in node.subscriptions}),
                            "srvs": sorted({"/" + s.srv_name.lstrip("/") for s in node.services})}
print(json.dumps(out), flush=True)
os._exit(0)    # the planner's worker thread: nothing to finish
"""


@pytest.fixture(scope="module")
def endpoints(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, list[str]]]:
    """{node name: {"subs": topics, "srvs": services}} of the four stack nodes."""
    home = tmp_path_factory.mktemp("stack_inputs")
    out = subprocess.run([PYTHON, "-c", ENDPOINTS], cwd=ROOT, env=ros_env(ROS_HOME=str(home)),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.splitlines()[-1])


@pytest.mark.ros
def test_the_four_stack_nodes_were_built(endpoints: dict[str, dict[str, list[str]]]) -> None:
    assert sorted(endpoints) == sorted(STACK_NODES)


@pytest.mark.ros
def test_every_subscription_of_a_stack_node_is_guarded(endpoints: dict[str, dict[str, list[str]]]) -> None:
    assert "/field" in endpoints["field_driver"]["subs"]     # configured
    unguarded = {node: [t for t in e["subs"] if not is_stack_input(t)] for node, e in endpoints.items()}
    assert not any(unguarded.values()), unguarded


@pytest.mark.ros
def test_every_service_of_a_stack_node_has_its_events_guarded(endpoints: dict[str, dict[str, list[str]]]) -> None:
    unguarded = {node: [s for s in e["srvs"] if not is_stack_input(f"{s}/_service_event")]
                 for node, e in endpoints.items()}
    assert not any(unguarded.values()), unguarded
    served = {s for e in endpoints.values() for s in e["srvs"]}
    assert set(INPUT_SERVICES) <= served, sorted(set(INPUT_SERVICES) - served)


@pytest.mark.ros
def test_every_listed_input_is_subscribed_by_a_stack_node(endpoints: dict[str, dict[str, list[str]]]) -> None:
    subscribed = {t for e in endpoints.values() for t in e["subs"]}
    assert set(INPUT_TOPICS) - subscribed == NOT_SUBSCRIBED_BY_DEFAULT
    assert "/robot1/goal" in subscribed and is_stack_input("/robot1/goal")


def test_inputs_are_told_from_other_topics() -> None:
    for topic in ("/robots/goals", "/robot7/goal", "/clock", "/diagnostics", "/cancel/_service_event",
                  "/planner/set_parameters/_service_event", "/field_driver/change_state/_service_event"):
        assert is_stack_input(topic), topic
    for topic in ("/plan", "/robot1/plan", "/chatter", "/a/b/goal",
                  "/player/pause/_service_event", "/cancel"):
        assert not is_stack_input(topic), topic


def test_the_module_is_where_the_docs_say() -> None:
    assert (Path(ROOT) / "microdubins_ros" / "core" / "stack_inputs.py").is_file()
    assert "core/stack_inputs.py" in (Path(ROOT) / "docs" / "recording.md").read_text()


def test_a_sensor_nodes_images_are_replayed_into_it_but_its_services_are_guarded() -> None:
    """The camera detector makes a stack live (its own products are then withheld by the player),
    but the images it subscribes to are no stack input: a lab replays recorded frames into it."""
    from microdubins_ros.core.stack_inputs import LIVE_NODES, SENSOR_NODES
    assert set(LIVE_NODES) == set(STACK_NODES) | set(SENSOR_NODES) and "camera_detector" in SENSOR_NODES
    assert not is_stack_input("/camera/image_raw") and not is_stack_input("/camera/image_raw/compressed")
    assert is_stack_input("/camera/detections")
    assert is_stack_input("/camera_detector/set_parameters/_service_event")
