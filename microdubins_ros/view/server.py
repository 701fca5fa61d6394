"""The view server: the ROS graph forwarded to Foxglove/Lichtblick over the Foxglove WebSocket protocol.

Every topic with a publisher is discovered from the graph (every ``DISCOVERY_PERIOD``) and
advertised as a channel of its own: raw CDR from a ``raw=True`` subscription, the schema the
``ros2msg`` text rosbag2 writes (``bag.msgdefs``), so nothing is decoded or re-encoded on the
way.  The subscription's QoS follows the publishers (reliable and transient_local only when
every publisher offers them, as ros2 bag does).  A scene (``/scene``, ``foxglove.SceneUpdate``)
is drawn from ``core.scene`` at ``SCENE_RATE`` Hz of wall time while a client subscribes to it.
Goals the app publishes (client publish capability) go to the planner's goal topics
(``view.goals``).  The WebSocket server (foxglove-sdk) speaks the ws-protocol messages; it
accepts clients offering the ``foxglove.sdk.v1`` subprotocol, as current Foxglove and
Lichtblick do beside ``foxglove.websocket.v1``.  It listens on a private loopback port behind
``view.gate``, which caps the clients and bounds each one's queue; the gate's counts go to
``/diagnostics`` (status ``microdubins/view``) every ``STATUS_PERIOD`` s.

Images (``sensor_msgs/Image`` and ``CompressedImage``: /camera/image_raw, /camera/detections_image,
``<topic>/compressed``) are forwarded the same way, which the Foxglove Image panel shows; a
camera's 30-200 frames/s of up to 4 MB each would saturate a browser, so each image topic is
subscribed with depth 1 (the newest frame) and forwarded at most ``image_rate`` Hz of wall time
(``IMAGE_RATE``; 0: every frame), and only while an app subscribes to it.

The rest of a ROS connection, as foxglove_bridge offers it: the stack's services
(``view.services``: called from the app's Service Call panel, CDR both ways), its nodes'
parameters (``view.parameters``: get, set, subscribe, through each node's parameter services),
the connection graph (``view.connection_graph``: while an app subscribes to it, read every
``GRAPH_PERIOD`` s and sent when it changes), and time: while /clock has a publisher (the stack
runs on sim time) serverInfo offers ``time``, each /clock message is broadcast, and messages
are logged at the clock's time (the spec's one time source); when /clock comes or goes the
session is renewed, so apps get the new serverInfo.  serverInfo's metadata names
``ROS_DISTRO`` (the SDK sets none: the gate adds it).
"""
from __future__ import annotations

import functools
import os
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

import foxglove
import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from foxglove.channels import SceneUpdateChannel
from foxglove.websocket import Capability, ServerListener
from geometry_msgs.msg import PointStamped, PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rcl_interfaces.srv import GetParameters
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import MagneticField

from ..bag.metadata import ROS_DISTRO
from ..bag.msgdefs import is_service_event_topic, message_definition
from ..bag.selection import is_hidden
from ..core.arena import Arena, ArenaError, read_arena
from ..core.arena_shapes import map_from_grid
from ..core.cdr import decode_pose_array, leading_time_ns, yaw_from_quaternion
from ..core.names import check_namespace, relative, ros_args, strip
from ..core.scene import Scene
from ..core.units import NS_PER_S
from ..nodes import qos as stack_qos
from ..nodes.messages import message_class
from ..nodes.spinning import spin_while
from . import connection_graph, gate, goals
from .parameters import ParameterBridge
from .scene_update import ARENA_EVERY, scene_update
from .services import ServiceBridge, served_services

SCENE_TOPIC = "/scene"
#: The planner's occupancy grid: drawn in /scene when no arena file is known.
MAP_TOPIC = "/map"
SCENE_RATE = 10.0
DISCOVERY_PERIOD = 0.5
PLANNER_STATUS = "microdubins/planner"
VIEW_STATUS = "microdubins/view"
STATUS_PERIOD = 1.0
#: Defaults of ``microdubins view --max-clients``, ``--client-queue`` [MiB], ``--stall-timeout`` [s].
MAX_CLIENTS = 8
CLIENT_QUEUE_MIB = 8.0
STALL_TIMEOUT = 10.0
#: Nodes that hold the shared robot parameters, asked in this order (a rig runs no simulator).
ROBOT_PARAMETERS = ("/simulator/get_parameters", "/planner/get_parameters", "/tracker_bridge/get_parameters")
#: Default of ``microdubins view --image-rate`` [Hz]: frames forwarded per image topic at most.
IMAGE_RATE = 10.0
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
#: Foxglove apps publish in the first of these they support: json first (see ``view.goals``).
SUPPORTED_ENCODINGS = ["json", "cdr"]
CAPABILITIES = [Capability.ClientPublish, Capability.Services, Capability.Parameters,
                Capability.ConnectionGraph, Capability.Time]
CLOCK_TOPIC = "/clock"
#: How long a goal from the app waits for its subscriber to be matched [s], polled every GOAL_POLL s.
GOAL_WAIT = 20.0
GOAL_POLL = 0.05
#: How often the connection graph is read while an app subscribes to it [s].
GRAPH_PERIOD = 1.0


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


class SceneFeed:
    """Decodes the stack's topics into the scene model (executor thread only)."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene

    def handler(self, topic: str) -> Callable[[bytes], None] | None:
        """The scene update for messages on ``topic``, or None if the scene does not use it."""
        fixed = {"/robots/poses": self.scene.update_pose_array, "/field/applied": self._field,
                 "/diagnostics": self._diagnostics, "/goal_pose": self._goal_pose,
                 "/clicked_point": lambda data: self._point(data, ""), "/robots/goals": self._fleet_goal,
                 MAP_TOPIC: self._map}
        if topic in fixed:
            return fixed[topic]
        parts = topic.strip("/").split("/")
        if len(parts) == 2 and parts[1] == "plan" and parts[0] != "robots":
            return lambda data: self._plan(parts[0], data)
        if len(parts) == 2 and parts[1] == "goal":
            return lambda data: self._point(data, parts[0])
        return None

    def _field(self, data: bytes) -> None:
        msg = deserialize_message(data, MagneticField)
        self.scene.update_field(_ns(msg.header.stamp), msg.magnetic_field.z)

    def _diagnostics(self, data: bytes) -> None:
        for status in deserialize_message(data, DiagnosticArray).status:
            if status.name == PLANNER_STATUS:
                self.scene.update_status({kv.key: kv.value for kv in status.values})

    def _map(self, data: bytes) -> None:
        """The planner's /map, unless an arena file (exact polygons and circles) is drawn."""
        if self.scene.arena_source not in ("", MAP_TOPIC):
            return
        msg = deserialize_message(data, OccupancyGrid)
        q = msg.info.origin.orientation
        yaw = float(yaw_from_quaternion(np.array([[q.x, q.y, q.z, q.w]]))[0])
        grid = map_from_grid(bytes(np.asarray(msg.data, dtype=np.int8).tobytes()), msg.info.width, msg.info.height,
                             msg.info.resolution, (msg.info.origin.position.x, msg.info.origin.position.y),
                             round(yaw, 12), MAP_TOPIC)
        self.scene.set_arena(Arena(grid=grid), MAP_TOPIC)

    def _goal_pose(self, data: bytes) -> None:
        msg = deserialize_message(data, PoseStamped)
        self.scene.set_goal("", msg.pose.position.x, msg.pose.position.y, stamp_ns=_ns(msg.header.stamp))

    def _point(self, data: bytes, robot: str) -> None:
        msg = deserialize_message(data, PointStamped)
        self.scene.set_goal(robot, msg.point.x, msg.point.y, stamp_ns=_ns(msg.header.stamp))

    def _fleet_goal(self, data: bytes) -> None:
        t, _, poses = decode_pose_array(data)
        if len(poses) == self.scene.n:   # without the planner's fleet_robots: all robots, in order
            self.scene.set_fleet_goals(self.scene.names, poses[:, :2], t)

    def _plan(self, robot: str, data: bytes) -> None:
        msg = deserialize_message(data, Path)
        self.scene.set_plan(robot, np.array([_ns(p.header.stamp) for p in msg.poses], dtype=np.int64),
                            np.array([(p.pose.position.x, p.pose.position.y) for p in msg.poses]).reshape(-1, 2))


class _Listener(ServerListener):
    """The WebSocket server's callbacks (foxglove-sdk threads): client channels and their data,
    parameters (through ``view.params``) and the connection graph's subscription."""

    def __init__(self, view: ViewServer) -> None:
        self.view = view
        self.lock = threading.Lock()
        self.channels: dict[tuple[int, int], goals.GoalChannel] = {}

    def on_subscribe(self, client: Any, channel: Any) -> None:
        return None

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        try:
            accepted = goals.accept_channel(channel.topic, channel.encoding, channel.schema_name or "")
        except goals.GoalRejected as exc:
            self.view.warn(str(exc))
            return
        with self.lock:
            self.channels[(client.id, channel.id)] = accepted

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        with self.lock:
            self.channels.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        with self.lock:
            channel = self.channels.get((client.id, client_channel_id))
        if channel is None:
            return
        try:
            msg = goals.decode(channel, data)
        except goals.GoalRejected as exc:
            self.view.warn(str(exc))
            return
        self.view.publish_goal(channel.ros_topic, msg)

    def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
        params = self.view.params
        return params.get(param_names) if params is not None else []

    def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
        params = self.view.params
        return params.set(parameters) if params is not None else []

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        if self.view.params is not None:
            self.view.params.subscribe(param_names)

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        if self.view.params is not None:
            self.view.params.unsubscribe(param_names)

    def on_connection_graph_subscribe(self) -> None:
        self.view.graph_wanted = True      # published from the executor thread (the SDK forbids it here)
        self.view.graph_sent = None

    def on_connection_graph_unsubscribe(self) -> None:
        self.view.graph_wanted = False


class ViewServer:
    """The WebSocket server and its ROS node (own context, spun on a background thread)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 8765, out: TextIO | None = None, *,
                 max_clients: int = MAX_CLIENTS, client_queue_mib: float = CLIENT_QUEUE_MIB,
                 stall_timeout: float = STALL_TIMEOUT, image_rate: float = IMAGE_RATE,
                 arena: Arena | None = None, arena_source: str = "", namespace: str = "") -> None:
        self.out = out if out is not None else sys.stderr
        self.namespace = check_namespace(namespace)   # the stack's (core/names): its topics only
        self.image_period = 1.0 / image_rate if image_rate > 0 else 0.0
        self.images_forwarded = 0                # image frames sent to the apps
        self.images_capped = 0                   # image frames left out by the rate cap
        self.scene = Scene()
        if arena is not None:   # --arena FILE: the stack's arena_file and /map are not drawn then
            self.scene.set_arena(arena, arena_source or "--arena")
        self._arena_fixed = arena is not None
        self._drawn_arena = -1
        self._draws = 0
        self.feed = SceneFeed(self.scene)
        self.forwarded: dict[str, Any] = {}      # topic -> foxglove channel
        self._skipped: set[str] = set()
        self._drawn_generation = -1
        self._robots_known = False
        self._param_future: Any = None
        self._param_client: Any = None
        self._extras = ["arena_file", "robot_body_radius"]   # asked once the robots are known
        self.params: ParameterBridge | None = None
        self._goal_lock = threading.Lock()
        self._waiting_goals: dict[str, tuple[Any, float]] = {}   # ROS topic -> (goal, deadline)
        self.graph_wanted = False                # an app subscribes to the connection graph
        self.graph_sent: connection_graph.GraphSnapshot | None = None
        self.sim_time = False                    # /clock has a publisher: time is the clock's
        self.clock_ns: int | None = None
        self.fox = foxglove.Context()
        self.server = foxglove.start_server(     # reached through the gate only
            name="microdubins", host="127.0.0.1", port=0, capabilities=CAPABILITIES,
            supported_encodings=SUPPORTED_ENCODINGS, server_listener=_Listener(self), context=self.fox)
        try:
            self.gate = gate.Gate(host, port, self.server.port, max_clients, int(client_queue_mib * gate.MIB),
                                  stall_timeout, self.say, server_info=self._server_info)
        except BaseException:
            self.server.stop()
            raise
        try:
            self.scene_channel = SceneUpdateChannel(SCENE_TOPIC, context=self.fox)
            self.context = Context()
            rclpy.init(context=self.context, args=[], signal_handler_options=SignalHandlerOptions.NO)
            rules = ros_args(self.namespace)
            self.node = Node("microdubins_view", context=self.context, start_parameter_services=False,
                             cli_args=["--ros-args", *rules] if rules else None)
            forwarded_to = dict(goals.GOAL_TOPICS.values())      # ROS topic -> message class
            self.goal_pubs = {t: self.node.create_publisher(cls, relative(t), stack_qos.GOAL_LATCHED)
                              for t, cls in forwarded_to.items()}
            self.param_clients = [self.node.create_client(GetParameters, relative(srv)) for srv in ROBOT_PARAMETERS]
            self.services = ServiceBridge(self.node, self.server, self.say)
            self.params = ParameterBridge(self.node, self.server, self.warn)
            self.node.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, stack_qos.CLOCK)
            self.node.create_timer(GRAPH_PERIOD, self._publish_graph)
            self.node.create_timer(DISCOVERY_PERIOD, self._discover)
            self.node.create_timer(1.0 / SCENE_RATE, self._draw)
            self.node.create_timer(0.25, self._ask_robots)
            self.node.create_timer(GOAL_POLL, self._send_waiting_goals)
            self.status_pub = self.node.create_publisher(DiagnosticArray, "/diagnostics", stack_qos.DIAGNOSTICS)
            self.node.create_timer(STATUS_PERIOD, self._publish_status)
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self._thread = threading.Thread(target=self._spin, name="view-ros", daemon=True)
            self._thread.start()
        except BaseException:
            self.gate.close()
            self.server.stop()
            raise

    @property
    def port(self) -> int:
        """The port the view listens on (the one asked for, or the free one picked for 0)."""
        return self.gate.port

    def _spin(self) -> None:
        spin_while(self.executor, self.context.ok, 0.1, "microdubins view", self.out)

    def say(self, text: str) -> None:
        """One line on ``out`` (any thread)."""
        print(f"microdubins view: {text}", file=self.out, flush=True)

    def warn(self, text: str) -> None:
        """One line on ``out`` and a warning status to the connected apps."""
        self.say(text)
        try:
            self.server.publish_status(text, foxglove.StatusLevel.Warning)
        except Exception:
            pass

    def _server_info(self, info: dict[str, Any]) -> dict[str, Any]:
        """serverInfo as the apps get it (gate thread): ROS_DISTRO in the metadata (the
        environment's, else the distro of the wheels), ``time`` only while the stack has a clock."""
        info["metadata"] = {**(info.get("metadata") or {}), "ROS_DISTRO": os.environ.get("ROS_DISTRO") or ROS_DISTRO}
        if not self.sim_time:
            info["capabilities"] = [c for c in info.get("capabilities", []) if c != "time"]
        return info

    def log_time(self) -> int | None:
        """The log time of a forwarded message: the clock's under sim time, else now (None)."""
        return self.clock_ns if self.sim_time else None

    def publish_goal(self, topic: str, msg: Any) -> None:
        """Forward one goal from the app to the planner's topic (any thread).  The goal
        subscriptions are volatile, so a goal published before the view has matched them is
        lost: until it has (DDS discovery of a planner has been seen to take up to 10 s), the
        goal waits, the latest per topic, for at most ``GOAL_WAIT`` s (``_send_waiting_goals``)."""
        if self._goal_readers_matched(topic):
            self.goal_pubs[topic].publish(msg)
            return
        with self._goal_lock:
            self._waiting_goals[topic] = (msg, time.monotonic() + GOAL_WAIT)
        self.say(f"{topic}: no subscriber matched yet; the goal is sent once one is (at most {GOAL_WAIT:g} s)")

    def _goal_readers_matched(self, topic: str) -> bool:
        """Another node subscribes to ``topic``, and the goal publisher matches every subscription."""
        pub = self.goal_pubs[topic]
        readers = self.node.get_subscriptions_info_by_topic(pub.topic_name)   # /goal_pose, or /lab1/goal_pose
        return any(not self._is_own(r) for r in readers) and pub.get_subscription_count() >= len(readers)

    def _send_waiting_goals(self) -> None:
        """Publish the goals that waited for a subscriber once it matched; drop stale ones."""
        with self._goal_lock:
            waiting = list(self._waiting_goals.items())
        for topic, (msg, deadline) in waiting:
            ready = self._goal_readers_matched(topic)
            if ready or time.monotonic() > deadline:
                with self._goal_lock:
                    if self._waiting_goals.get(topic, (None,))[0] is msg:
                        del self._waiting_goals[topic]
                if ready:
                    self.goal_pubs[topic].publish(msg)
                else:
                    self.warn(f"{topic}: goal dropped: no subscriber matched within {GOAL_WAIT:g} s "
                              "(is the planner running?)")

    # -- executor thread ---------------------------------------------------------------------
    def _discover(self) -> None:
        """Subscribe to every new topic that has a publisher, and advertise it; offer the
        services and parameters of the graph; follow whether the stack has a clock."""
        served = {name: types for name, types in served_services(self.node).items()
                  if strip(name, self.namespace) is not None}     # this rig's only: not another's /reset
        self.services.sync(served)
        if self.params is not None:
            self.params.sync(set(served))
        clock = self.node.resolve_topic_name(CLOCK_TOPIC)     # /clock, or the namespace's (remapped)
        clocked = any(not self._is_own(p) for p in self.node.get_publishers_info_by_topic(clock))
        if clocked != self.sim_time:
            self.sim_time = clocked
            self.say(f"{clock} {'found: the apps follow sim time' if clocked else 'gone: wall time'}")
            self.server.clear_session()          # a new serverInfo: with (or without) time
        for topic, types in self.node.get_topic_names_and_types():
            if topic in self.forwarded or topic in self._skipped or is_hidden(topic) \
                    or strip(topic, self.namespace) is None:   # another rig's
                continue
            if len(types) != 1 or is_service_event_topic(topic, types[0]):
                continue
            publishers = [p for p in self.node.get_publishers_info_by_topic(topic) if not self._is_own(p)]
            if publishers:
                self._forward(topic, types[0], publishers)

    def _is_own(self, info: Any) -> bool:
        return bool(info.node_name == self.node.get_name() and info.node_namespace == self.node.get_namespace())

    def _on_clock(self, msg: Clock) -> None:
        self.clock_ns = _ns(msg.clock)
        if self.sim_time:
            self.server.broadcast_time(self.clock_ns)

    def _publish_graph(self) -> None:
        """The connection graph, while an app subscribes to it, when it changed."""
        if not self.graph_wanted:
            return
        graph = connection_graph.snapshot(self.node, lambda name: strip(name, self.namespace) is not None)
        if graph != self.graph_sent:
            self.server.publish_connection_graph(graph.graph())
            self.graph_sent = graph

    def _forward(self, topic: str, type_name: str, publishers: list[Any]) -> None:
        definition = message_definition(type_name)
        try:
            cls = message_class(type_name)
        except Exception:
            cls = None
        if cls is None or definition.encoding not in ("ros2msg", "ros2idl"):
            self._skipped.add(topic)
            print(f"microdubins view: {topic} not forwarded (no definition of {type_name})", file=self.out)
            return
        channel = foxglove.Channel(topic, message_encoding="cdr", context=self.fox, schema=foxglove.Schema(
            name=type_name, encoding=definition.encoding, data=definition.text.encode()))
        if type_name in IMAGE_TYPES:
            self.node.create_subscription(cls, topic, self._image_forwarder(channel),
                                          stack_qos.subscription_qos(publishers, depth=1), raw=True)
            self.forwarded[topic] = channel
            return
        feed = self.feed.handler(strip(topic, self.namespace) or topic)
        is_clock = type_name == "rosgraph_msgs/msg/Clock"

        def on_message(data: bytes) -> None:
            # a clock message is logged at its own time: the latest /clock taken by _on_clock may
            # already be newer than this one when the executor runs behind
            channel.log(data, log_time=leading_time_ns(data) if is_clock and self.sim_time else self.log_time())
            if feed is not None:
                try:
                    feed(data)
                except Exception as exc:   # a message the scene cannot use: the data still went out
                    print(f"microdubins view: {topic}: {exc}", file=self.out)
        self.node.create_subscription(cls, topic, on_message, stack_qos.subscription_qos(publishers), raw=True)
        self.forwarded[topic] = channel

    def _image_forwarder(self, channel: Any) -> Callable[[bytes], None]:
        """The callback of one image topic: a frame goes out only while an app subscribes, and at
        most once per ``image_period`` s (the others are counted)."""
        last = [-float("inf")]

        def on_image(data: bytes) -> None:
            if not channel.has_sinks():
                return
            now = time.monotonic()
            if now - last[0] < self.image_period:
                self.images_capped += 1
                return
            last[0] = now
            channel.log(data, log_time=self.log_time())
            self.images_forwarded += 1
        return on_image

    def _ask_robots(self) -> None:
        """The robots' names and radii from the shared robot parameters (the simulator's, else
        the planner's or the tracker bridge's), until they come; then, from the node that gave
        them, ``arena_file`` and ``robot_body_radius``, one request each (a node answers a
        request naming a parameter it lacks, or one that is unset, with no values at all)."""
        if self._param_future is not None or (self._robots_known and not self._extras):
            return
        if not self._robots_known:
            client = next((c for c in self.param_clients if c.service_is_ready()), None)
            if client is None:
                return
            self._param_client, names, done = client, ["robot_names", "robot_radius"], self._on_robots
        else:
            name = self._extras.pop(0)
            names, done = [name], functools.partial(self._on_extra, name)
        self._param_future = self._param_client.call_async(GetParameters.Request(names=names))
        self._param_future.add_done_callback(done)

    def _on_robots(self, future: Any) -> None:
        self._param_future = None
        try:
            names, radius = future.result().values
            names, radius = list(names.string_array_value), list(radius.double_array_value)
            self.scene.set_robots(names, radius if radius else None)
            self._robots_known = bool(names)
        except Exception:
            pass

    def _on_extra(self, name: str, future: Any) -> None:
        """``arena_file`` or ``robot_body_radius`` of the node that named the robots (none: nothing drawn)."""
        self._param_future = None
        try:
            values = future.result().values
        except Exception:
            return
        if not values:
            return
        if name == "robot_body_radius":
            try:
                self.scene.set_bodies(list(values[0].double_array_value) or None)
            except ValueError as exc:
                self.say(f"robot_body_radius not drawn: {exc}")
        else:
            self._read_stack_arena(values[0].string_value)

    def _read_stack_arena(self, path: str) -> None:
        """The stack's ``arena_file`` (exact obstacles), unless ``--arena`` gave one; a file this
        machine cannot read is said once, and /map is drawn instead."""
        if self._arena_fixed or not path:
            return
        self._arena_fixed = True
        try:
            self.scene.set_arena(read_arena(path), path)
        except (ArenaError, OSError) as exc:
            self.say(f"the stack's arena_file is not drawn ({exc}); drawing {MAP_TOPIC} instead")

    def _publish_status(self) -> None:
        """The gate's counts on /diagnostics: WARN while a connected client has had messages dropped."""
        clients = dict(self.gate.clients)
        behind = {n: c for n, c in clients.items() if c["dropped"]}
        values = [KeyValue(key="clients", value=str(len(clients))),
                  KeyValue(key="max_clients", value=str(self.gate.max_clients)),
                  KeyValue(key="refused", value=str(self.gate.refused)),
                  KeyValue(key="images_forwarded", value=str(self.images_forwarded)),
                  KeyValue(key="images_capped", value=str(self.images_capped))]
        values += [KeyValue(key=f"client #{n} dropped", value=f"{c['dropped']} messages ({c['dropped_bytes']} bytes), "
                                                              f"{c['peer']}") for n, c in behind.items()]
        message = (f"{len(behind)} of {len(clients)} clients are not keeping up: oldest messages dropped"
                   if behind else f"{len(clients)} clients")
        status = DiagnosticStatus(name=VIEW_STATUS, hardware_id="microdubins_view", message=message,
                                  level=DiagnosticStatus.WARN if behind else DiagnosticStatus.OK, values=values)
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.status_pub.publish(msg)

    def _draw(self) -> None:
        if not self.scene_channel.has_sinks():
            return
        clear = self.scene.generation != self._drawn_generation
        self._drawn_generation = self.scene.generation
        arena = self.scene.arena_generation != self._drawn_arena or self._draws % ARENA_EVERY == 0
        self._drawn_arena = self.scene.arena_generation
        self._draws += 1
        self.scene_channel.log(scene_update(self.scene, clear=clear, arena=arena), log_time=self.log_time())

    def close(self) -> None:
        """Stop the gate and the server, then the node (whatever was started)."""
        try:
            self.gate.close()
            self.server.stop()
        finally:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            self.context.try_shutdown()
            self._thread.join(timeout=2.0)

    def __enter__(self) -> ViewServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
