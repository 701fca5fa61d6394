"""``microdubins view`` against a running stack, through a plain WebSocket client that speaks the
Foxglove WebSocket protocol's documented messages: serverInfo, advertise, subscribe, binary
message data (opcode 1), client advertise and client message data (opcode 1), status.

The stack (two robots of R = 1 m and 0.5 m) and the view server start once for the module.
"""
from __future__ import annotations

import base64
import contextlib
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
            elif frame[0] == 0x02:     # time (the stack runs on sim time: test_view_connection.py)
                assert len(frame) == 9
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
        proc, url = procs.view()
        yield client, url, proc
        status, _, err = stop(proc, timeout=15)
        assert status == 0, f"view exited {status}: {err[-2000:]}"


@pytest.fixture
def ws(view):
    websockets_sync = pytest.importorskip("websockets.sync.client")
    with websockets_sync.connect(view[1], subprotocols=SUBPROTOCOLS, open_timeout=10, max_size=None,
                                 max_queue=None) as conn:   # (unread time messages would hold up the close)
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


def _view_is_forwarding(ws: Client) -> None:
    """Wait until the view forwards the stack's poses to this client (it has discovered the
    stack and its loop answers), as an app's user sees before clicking a goal."""
    assert ws.pump(lambda: ws.server_info and "/robots/poses" in ws.channels, 30)
    ws.subscribe({ws.channels["/robots/poses"]["id"]: 99})
    assert ws.pump(lambda: ws.messages.get(99), 30)
    ws.send({"op": "unsubscribe", "subscriptionIds": [99]})  # (unread, its messages would fill the socket)


def _publish_until_heard(ws: Client, client: Any, channel_id: int, payload: bytes, goal_id: str) -> None:
    """Publish the app's goal until the planner reports on it (at most 3 times, 10 s apart),
    reading the socket meanwhile. A goal from the app is sometimes lost between the view and the
    planner (not understood: docs/visualization.md); a user would click again, and so does this."""
    for _ in range(3):
        ws.publish(channel_id, payload)
        if ws.pump(lambda: client.verdict(goal_id, 0.05, ("planning", "executing", "arrived", "failed")), 10):
            return


@pytest.mark.ros
def test_goal_from_the_app_cdr(ws, view):
    """A client advertises /goal_pose (cdr, as an app whose server lists cdr first would) and
    publishes a PoseStamped: the planner drives robot1 there to 1e-6 R."""
    client = view[0]
    _view_is_forwarding(ws)
    ws.send({"op": "advertise", "channels": [{"id": 7, "topic": "/goal_pose", "encoding": "cdr",
                                              "schemaName": "geometry_msgs/msg/PoseStamped"}]})
    _publish_until_heard(ws, client, 7, _goal_pose_cdr(4.0, 4.0, sec=1001), "1001.000000000")
    _arrived(client, "1001.000000000", (4.0, 4.0), RADII[0])


@pytest.mark.ros
def test_goal_from_the_app_json(ws, view):
    """What Foxglove and Lichtblick send with this server (json, its first encoding): a
    /clicked_point PointStamped with a {sec, nsec} stamp; the planner drives robot1 there."""
    client = view[0]
    _view_is_forwarding(ws)
    ws.send({"op": "advertise", "channels": [{"id": 3, "topic": "/clicked_point", "encoding": "json",
                                              "schemaName": "geometry_msgs/PointStamped"}]})
    point = {"header": {"stamp": {"sec": 1002, "nsec": 5}, "frame_id": "map"},
             "point": {"x": 1.0, "y": -2.0, "z": 0.0}}
    _publish_until_heard(ws, client, 3, json.dumps(point).encode(), "1002.000000005")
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
    (("--max-clients", "0"), "argument --max-clients: must be from 1 to 1000"),
    (("--client-queue", "-1"), "argument --client-queue: must be > 0"),
    (("--stall-timeout", "soon"), "argument --stall-timeout: not a number"),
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


# ---- slow and stalled clients, the client cap (issue 23 item 10) -------------------------------

BUSY_TOPIC = "/busy"
BUSY_POSES = 4000            # a 224 kB PoseArray: a big fleet's poses
BUSY_RATE = 50.0             # Hz: about 11 MB/s to every subscribed client
LIMITS = {"--max-clients": "4", "--client-queue": "1", "--stall-timeout": "5"}


def _busy_publisher(stop_event: threading.Event) -> tuple[Any, threading.Thread]:
    """A node publishing a big PoseArray on /busy at ``BUSY_RATE`` until ``stop_event``."""
    from geometry_msgs.msg import Pose, PoseArray
    from rclpy.serialization import serialize_message

    from helpers import PrivateNode
    node = PrivateNode("busy_publisher")
    pub = node.node.create_publisher(PoseArray, BUSY_TOPIC, 10)
    msg = PoseArray()
    msg.header.frame_id = "map"
    msg.poses = [Pose() for _ in range(BUSY_POSES)]
    data = serialize_message(msg)

    def run() -> None:
        while not stop_event.wait(1.0 / BUSY_RATE):
            pub.publish(data)
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return node, thread


def _stalling_client(url: str, contexts: contextlib.ExitStack) -> tuple[Client, int]:
    """A client that subscribes to /busy and then never reads again: a 4 KiB receive buffer
    and a one-frame receive queue, so its socket stops being read at once.  (client, local port)"""
    import socket as socket_module

    from websockets.sync.client import connect
    host, port = url.removeprefix("ws://").split(":")
    sock = socket_module.socket(socket_module.AF_INET, socket_module.SOCK_STREAM)
    sock.setsockopt(socket_module.SOL_SOCKET, socket_module.SO_RCVBUF, 4096)
    sock.settimeout(10)
    sock.connect((host, int(port)))
    conn = contexts.enter_context(connect(url, sock=sock, subprotocols=SUBPROTOCOLS, open_timeout=10,
                                          max_size=None, max_queue=1))
    client = Client(conn)
    assert client.pump(lambda: BUSY_TOPIC in client.channels, 30), "no /busy channel"
    client.subscribe({client.channels[BUSY_TOPIC]["id"]: 1})
    return client, sock.getsockname()[1]


@pytest.mark.ros
@pytest.mark.slow
def test_stalled_clients_are_bounded_counted_and_dropped_and_the_cap_refuses(view: Any) -> None:
    """Three clients subscribe to an 11 MB/s topic and stop reading, beside one that reads.
    The view's RSS stays within 150 MB of what it was (foxglove-sdk alone keeps 1,024 messages
    per client: 690 MB for these three); each stalled client gets one line when its oldest
    messages start to be dropped and one with its count when, after --stall-timeout, it is
    disconnected; /diagnostics says so; the fifth client over --max-clients 4 gets HTTP 503; the
    reading client keeps its connection and its data; once the stalled ones are gone a new
    client connects."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    from helpers import rss_kib
    from microdubins_ros.nodes import qos
    stop_event = threading.Event()
    publisher, thread = _busy_publisher(stop_event)
    view_statuses: list[Any] = []
    publisher.node.create_subscription(
        DiagnosticArray, "/diagnostics", lambda m: view_statuses.extend(
            st for st in m.status if st.name == "microdubins/view"), qos.DIAGNOSTICS)
    spinner = threading.Thread(target=lambda: publisher.spin_until(stop_event.is_set, 600), daemon=True)
    spinner.start()
    with Processes() as procs:
        args = [a for kv in LIMITS.items() for a in kv]
        proc, url = procs.view(*args)
        err = _err_lines(proc)
        clients: list[Any] = []
        contexts = contextlib.ExitStack()
        try:
            with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10, max_size=None) as conn:
                reader = Client(conn)
                assert reader.pump(lambda: BUSY_TOPIC in reader.channels, 30), reader.channels.keys()
                reader.subscribe({reader.channels[BUSY_TOPIC]["id"]: 9})
                assert reader.pump(lambda: len(reader.messages.get(9, [])) >= 20, 30), "the reader got no /busy data"
                baseline = rss_kib(proc.pid)
                stalled = [_stalling_client(url, contexts) for _ in range(3)]
                clients = [c for c, _ in stalled]
                with pytest.raises(InvalidStatus) as refused:
                    connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10)
                assert refused.value.response.status_code == 503
                assert b"4 clients connected" in refused.value.response.body

                peak = [baseline]
                ports = [port for _, port in stalled]

                def all_dropped_and_gone() -> bool:
                    peak[0] = max(peak[0], rss_kib(proc.pid))
                    assert peak[0] - baseline < 150 * 1024, f"RSS grew {(peak[0] - baseline) / 1024:.0f} MB"
                    reader.pump(lambda: False, 0.2)            # the reader keeps reading
                    text = "".join(err)
                    return all(re.search(rf"\(127\.0\.0\.1:{p}\) is not keeping up: dropping its oldest", text)
                               and re.search(rf"\(127\.0\.0\.1:{p}\) disconnected \(stalled: took nothing for 5 s\): "
                                             r"[1-9]\d* messages", text) for p in ports)
                assert wait_until(all_dropped_and_gone, 90, interval=0.0), "".join(err)[-3000:]
                got_before = len(reader.messages.get(9, []))
                assert reader.pump(lambda: len(reader.messages.get(9, [])) >= got_before + 20, 30), \
                    "the reading client lost its data"
                assert f"127.0.0.1:{conn.socket.getsockname()[1]}) disconnected" not in "".join(err)
                behind = [st for st in view_statuses if st.level == DiagnosticStatus.WARN
                          and any(kv.key.endswith(" dropped") for kv in st.values)]
                assert behind, [st.message for st in view_statuses[-5:]]
                with connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10) as again:   # room again
                    assert Client(again).pump(lambda: True, 1)
            print(f"view RSS: {baseline / 1024:.0f} MB before the stalled clients, peak {peak[0] / 1024:.0f} MB")
        finally:
            for c in clients:
                c.ws.socket.close()
            contexts.close()
            stop_event.set()
            thread.join(timeout=5)
            spinner.join(timeout=5)
            publisher.close()
            status, _, _ = stop(proc, timeout=15)
        assert status == 0, "".join(err)[-2000:]


def _err_lines(proc: subprocess.Popen[str]) -> list[str]:
    """The child's stderr lines as they come (a thread drains the pipe)."""
    from helpers import _reader
    return _reader(proc)


@pytest.mark.ros
def test_a_client_offering_only_the_old_subprotocol_still_gets_400(view) -> None:
    """Through the gate, the SDK's own handshake answer is passed on (docs/visualization.md)."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect
    with pytest.raises(InvalidStatus) as refused:
        connect(view[1], subprotocols=["foxglove.websocket.v1"], open_timeout=10)
    assert refused.value.response.status_code == 400


def test_a_full_client_queue_drops_its_oldest_message_data_and_never_control() -> None:
    """``view.gate.ClientQueue``: past its byte limit the oldest droppable message (binary
    message data or time) goes first; JSON control messages and other binary replies stay; the
    newest message is kept even when it alone is over the limit."""
    pytest.importorskip("websockets")
    from microdubins_ros.view.gate import ClientQueue
    q = ClientQueue(limit=300)
    advertise, reply = '{"op": "advertise"}', b"\x03" + b"r" * 99   # control: JSON, a service reply
    data = [bytes([1]) + bytes([k]) * 99 for k in range(3)]           # message data, 100 bytes each
    assert [q.put(m) for m in (advertise, data[0], data[1])] == [0, 0, 0] and q.size == 219
    assert q.put(reply) == 1 and q.put(data[2]) == 1                 # data[0], then data[1] dropped
    assert [m for m, _ in q.items] == [advertise, reply, data[2]]
    big = bytes([1]) * 1000                                           # over the limit alone: kept
    assert q.put(big) == 1 and [m for m, _ in q.items] == [advertise, reply, big]
    assert (q.dropped, q.dropped_bytes, q.size) == (3, 300, len(advertise) + 100 + 1000)
    assert q.get() == advertise and q.size == 1100
