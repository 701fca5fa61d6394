"""``microdubins view`` against a running stack, through a plain WebSocket client that speaks the
Foxglove WebSocket protocol's documented messages: serverInfo, advertise, subscribe, binary
message data (opcode 1), client advertise and client message data (opcode 1), status.

The stack (two robots of R = 1 m and 0.5 m) and the view server start once for the module.
"""
from __future__ import annotations

import base64
import json
import math
import os
import re
import struct
import subprocess
import threading
from collections.abc import Callable
from typing import Any

import pytest

from helpers import PYTHON, ROOT, Processes, microdubins_here, ready_stack, stack_config, stop, wait_until

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]   # as Foxglove and Lichtblick offer
RADII = [1.0, 0.5]
ROBOTS = [("robot1", 0.0, 0.0, 0.0), ("robot2", 3.0, 0.0, 0.0)]


class Client:
    """A Foxglove WebSocket client: keeps serverInfo, channels by topic, statuses, and the
    binary messages per subscription id (as (log time, payload)).

    A subscription the server answers with "Unknown channel ID" is sent again: foxglove-sdk
    0.30 sends an ``advertise`` before it registers the channels for the client, so a subscribe
    sent the moment the advertise arrives can race it (seen here about once in ten runs)."""

    def __init__(self, connection: Any) -> None:
        self.ws = connection
        self.server_info: dict[str, Any] | None = None
        self.channels: dict[str, dict[str, Any]] = {}
        self.statuses: list[dict[str, Any]] = []
        self.messages: dict[int, list[tuple[int, bytes]]] = {}
        self.subscriptions: dict[int, int] = {}   # channel id -> subscription id

    def pump(self, until: Callable[[], Any], timeout: float) -> Any:
        """Receive until ``until()`` is truthy (its value) or ``timeout`` s passed (None)."""
        def step() -> Any:
            try:
                frame = self.ws.recv(timeout=0.05)
            except TimeoutError:
                return until()
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg["op"] == "serverInfo":
                    self.server_info = msg
                elif msg["op"] == "advertise":
                    self.channels.update({c["topic"]: c for c in msg["channels"]})
                elif msg["op"] == "status":
                    retry = re.fullmatch(r"Unknown channel ID: (\d+)", msg.get("message", ""))
                    if retry and int(retry.group(1)) in self.subscriptions:
                        self.subscribe({int(retry.group(1)): self.subscriptions[int(retry.group(1))]})
                    else:
                        self.statuses.append(msg)
            else:
                assert frame[0] == 0x01, f"unexpected binary opcode {frame[0]}"
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                self.messages.setdefault(sub, []).append((log_time, frame[13:]))
            return until()
        return wait_until(step, timeout, interval=0.0)

    def send(self, obj: dict[str, Any]) -> None:
        self.ws.send(json.dumps(obj))

    def subscribe(self, by_channel: dict[int, int]) -> None:
        """Subscribe: {channel id: subscription id}."""
        self.subscriptions.update(by_channel)
        self.send({"op": "subscribe", "subscriptions": [{"id": s, "channelId": c} for c, s in by_channel.items()]})

    def publish(self, channel_id: int, payload: bytes) -> None:
        """Client message data: opcode 1, u32 client channel id, payload."""
        self.ws.send(struct.pack("<BI", 0x01, channel_id) + payload)



@pytest.fixture(scope="module")
def view(tmp_path_factory):
    """(stack client, view url, view process): the stack and ``microdubins view --port 0``."""
    pytest.importorskip("foxglove")
    config = stack_config(ROBOTS, robot_radius=RADII)
    with ready_stack(config, tmp_path_factory.mktemp("view"), client="view_test") as (stack, client), \
            Processes() as procs:
        proc = procs.start([PYTHON, "-m", "microdubins_ros.cli", "view", "--port", "0"])
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
        found = wait_until(lambda: next((m for line in lines
                                         if (m := re.search(r"ws://localhost:(\d+)", line))), None), 30)
        assert found, f"no URL from the view server: {lines} {proc.poll()}"
        yield client, f"ws://127.0.0.1:{found.group(1)}", proc
        status, _, err = stop(proc, timeout=15)
        assert status == 0, f"view exited {status}: {err[-2000:]}"


@pytest.fixture
def ws(view):
    websockets_sync = pytest.importorskip("websockets.sync.client")
    with websockets_sync.connect(view[1], subprotocols=SUBPROTOCOLS, open_timeout=10, max_size=None) as conn:
        yield Client(conn)


@pytest.mark.ros
def test_server_info_and_channels(ws):
    """serverInfo offers client publish with json and cdr; the stack's topics are advertised as
    raw CDR with rosbag2's ros2msg schema text, and the scene as foxglove.SceneUpdate."""
    from microdubins_ros.bag.msgdefs import message_definition
    assert ws.pump(lambda: ws.server_info and {"/robots/poses", "/diagnostics", "/scene"} <= set(ws.channels), 20)
    assert "clientPublish" in ws.server_info["capabilities"]
    assert {"json", "cdr"} <= set(ws.server_info["supportedEncodings"])
    poses = ws.channels["/robots/poses"]
    assert (poses["encoding"], poses["schemaName"], poses["schemaEncoding"]) == \
        ("cdr", "geometry_msgs/msg/PoseArray", "ros2msg")
    assert poses["schema"] == message_definition("geometry_msgs/msg/PoseArray").text
    scene = ws.channels["/scene"]
    assert (scene["schemaName"], scene["encoding"]) == ("foxglove.SceneUpdate", "protobuf")


def _scene_class(channel: dict[str, Any]) -> Any:
    """The protobuf class of foxglove.SceneUpdate from the channel's schema (FileDescriptorSet)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in files.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.SceneUpdate"))


@pytest.mark.ros
def test_poses_and_scene(ws, view):
    """A subscribed /robots/poses message decodes (CDR) to both robots where they stand, and the
    scene draws them: a disc each of diameter 2R at the same positions, their names, turning circles."""
    from microdubins_ros.core.cdr import decode_pose_array
    assert ws.pump(lambda: {"/robots/poses", "/scene"} <= set(ws.channels), 20)
    ws.subscribe({ws.channels["/robots/poses"]["id"]: 1, ws.channels["/scene"]["id"]: 2})
    SceneUpdate = _scene_class(ws.channels["/scene"])

    def robots_entity() -> Any:
        for _, payload in ws.messages.get(2, []):
            entities = {e.id: e for e in SceneUpdate.FromString(payload).entities}
            robots = entities.get("robots")
            if robots is not None and [t.text for t in robots.texts] == [r[0] for r in ROBOTS]:
                return robots, entities
        ws.messages.pop(2, None)   # scenes drawn before the simulator's parameters came: dropped
        return None
    got = ws.pump(lambda: ws.messages.get(1) and robots_entity(), 20)
    assert got, f"no pose, or no scene naming {ROBOTS}: {len(ws.messages.get(1, []))} poses"
    robots, entities = got
    stamp, frame, poses = decode_pose_array(ws.messages[1][-1][1])
    assert frame == "map" and poses.shape == (2, 7)
    for k, (_, x, y, _) in enumerate(ROBOTS):
        assert poses[k, :2] == pytest.approx([x, y], abs=1e-12)    # no goal yet: the field is off
        disc = robots.cylinders[k]
        assert (disc.pose.position.x, disc.pose.position.y) == pytest.approx((x, y), abs=1e-12)
        assert disc.size.x == pytest.approx(2 * RADII[k])
    assert robots.frame_id == "map"
    assert len(entities["circles"].lines) == 2
    assert {"trails", "goals", "plans", "field"} <= set(entities)


def _goal_pose_cdr(x: float, y: float, sec: int) -> bytes:
    from geometry_msgs.msg import PoseStamped
    from rclpy.serialization import serialize_message
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp.sec = "map", sec
    msg.pose.position.x, msg.pose.position.y, msg.pose.orientation.w = x, y, 1.0
    return serialize_message(msg)


def _arrived(client: Any, goal_id: str, goal: tuple[float, float], robot_radius: float) -> None:
    """The planner's verdict on ``goal_id`` is arrival, and robot1's measured pose is within
    1e-6 R of ``goal`` once the plan has ended."""
    verdict = client.verdict(goal_id, 60)
    assert verdict is not None and verdict["state"] == "arrived", verdict
    assert float(verdict["final_error"]) < 1e-6 * robot_radius
    t_end = int(round(float(verdict["t_end"]) * 1e9))
    assert client.wait_for(lambda: client.poses is not None and client.poses.stamp_ns >= t_end, 10)
    err = math.hypot(*(client.poses.xy[0] - goal))
    assert err < 1e-6 * robot_radius, err


@pytest.mark.ros
def test_goal_from_the_app_cdr(ws, view):
    """A client advertises /goal_pose (cdr, as an app whose server lists cdr first would) and
    publishes a PoseStamped: the planner drives robot1 there to 1e-6 R."""
    client = view[0]
    assert ws.pump(lambda: ws.server_info, 20)
    ws.send({"op": "advertise", "channels": [{"id": 7, "topic": "/goal_pose", "encoding": "cdr",
                                              "schemaName": "geometry_msgs/msg/PoseStamped"}]})
    ws.publish(7, _goal_pose_cdr(4.0, 4.0, sec=1001))
    _arrived(client, "1001.000000000", (4.0, 4.0), RADII[0])


@pytest.mark.ros
def test_goal_from_the_app_json(ws, view):
    """What Foxglove and Lichtblick send with this server (json, its first encoding): a
    /clicked_point PointStamped with a {sec, nsec} stamp; the planner drives robot1 there."""
    client = view[0]
    assert ws.pump(lambda: ws.server_info, 20)
    ws.send({"op": "advertise", "channels": [{"id": 3, "topic": "/clicked_point", "encoding": "json",
                                              "schemaName": "geometry_msgs/PointStamped"}]})
    point = {"header": {"stamp": {"sec": 1002, "nsec": 5}, "frame_id": "map"},
             "point": {"x": 1.0, "y": -2.0, "z": 0.0}}
    ws.publish(3, json.dumps(point).encode())
    _arrived(client, "1002.000000005", (1.0, -2.0), RADII[0])


@pytest.mark.ros
def test_refused_publications(ws, view):
    """Publishing on a topic that is not a goal topic, or bytes that are not the goal's type,
    gets a warning status and reaches no ROS topic (the planner gets no goal)."""
    client = view[0]
    assert ws.pump(lambda: ws.server_info, 20)
    before = len(client.diagnostics)
    ws.send({"op": "advertise", "channels": [
        {"id": 1, "topic": "/field", "encoding": "cdr", "schemaName": "sensor_msgs/msg/MagneticField"},
        {"id": 2, "topic": "/goal_pose", "encoding": "cdr", "schemaName": "geometry_msgs/msg/PoseStamped"}]})
    ws.publish(2, b"\x00\x01\x00\x00garbage")
    assert ws.pump(lambda: len(ws.statuses) >= 2, 10), ws.statuses
    texts = " | ".join(s["message"] for s in ws.statuses)
    assert "/field is not forwarded" in texts and "not a CDR PoseStamped" in texts
    assert all(s["level"] == 1 for s in ws.statuses)   # warning
    client.wait_for(lambda: len(client.diagnostics) > before + 2, 3)   # the planner's 1 s status
    assert not [d for d in client.diagnostics[before:] if d.get("state") in ("planning", "executing")]


@pytest.mark.ros
@pytest.mark.parametrize("argv, words", [
    (("--port", "65536"), "argument --port: must be from 0 to 65535"),
    (("--port", "http"), "argument --port: not a port number"),
    (("--host", "example.org"), "argument --host: not an IP address"),
])
def test_bad_arguments_are_one_line(argv: tuple[str, ...], words: str) -> None:
    r = microdubins_here("view", *argv)
    assert r.returncode == 2 and words in r.stderr and r.stderr.count("\n") == 1, r.stderr


def test_without_the_extra_view_exits_2_and_nothing_else_imports_foxglove(tmp_path) -> None:
    """With foxglove-sdk missing (a stand-in package that fails to import), ``microdubins view``
    exits 2 naming the extra; building the whole CLI parser never imports foxglove."""
    fake = tmp_path / "foxglove"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('foxglove-sdk is not installed')\n")
    code = ("import sys\nfrom microdubins_ros.cli import build_parser, main\nbuild_parser()\n"
            "assert 'foxglove' not in sys.modules and 'microdubins_ros.view' not in sys.modules\n"
            "sys.exit(main(['view']))\n")
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{ROOT}"}
    r = subprocess.run([PYTHON, "-c", code], capture_output=True, text=True, timeout=60, env=env, cwd=ROOT)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == ("microdubins view: error: install the foxglove extra: "
                                "pip install microdubins_ros[foxglove]")


def test_only_a_loopback_bind_is_quiet() -> None:
    from microdubins_ros.commands.view import is_loopback, url
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2")
    assert url("127.0.0.1", 8765) == "ws://localhost:8765"
    assert url("10.0.0.5", 9000) == "ws://10.0.0.5:9000"
