"""A client of the running stack for the CLI tools, the demo and the tests.

Owns a private rclpy context and spins it on a background thread; keeps the latest robot
poses, the planner's diagnostics and the applied field changes, and sends goals.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, Pose, PoseArray, PoseStamped
from rclpy.client import Client
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from sensor_msgs.msg import MagneticField
from std_srvs.srv import SetBool, Trigger

from ..core.cdr import decode_pose_array, yaw_from_quaternion
from ..core.goal_record import TERMINAL_STATES
from ..core.names import check_namespace, resolve, ros_args
from . import qos
from .messages import stamp_ns, to_stamp
from .spinning import spin_thread

T = TypeVar("T")

#: The planner's fleet-goal topic: one target per robot.
FLEET_GOAL_TOPIC = "/robots/goals"


def spin_in_background(executor: SingleThreadedExecutor, context: Context, period: float = 0.05) -> threading.Thread:
    """Spin ``executor`` on a daemon thread until ``context`` is shut down (which ends it); a
    failing callback is reported and does not end it (``spinning``)."""
    return spin_thread(executor, context.ok, period, "microdubins client")


@dataclass(frozen=True)
class Poses:
    """Robot poses at one instant: stamp [ns], positions (N, 2) [m], yaws (N,) [rad]."""

    stamp_ns: int
    xy: np.ndarray
    yaw: np.ndarray


#: How long a fresh client node looks for recorders before it trusts the list it found [s]
#: (a one-shot goal tool's node exits after its goal: a recorder it had not yet discovered
#: then never got the latched goal; seen on loaded CI runs after 1-1.5 s, and here after 2 s
#: with a load on another domain: 3.5 s covers Fast DDS's 3 s participant announcement period),
#: and for how long the graph must have shown no new node before then.
RECORDER_DISCOVERY_S = 3.5
GRAPH_SETTLED_S = 0.5
#: After a new service client finds its server: time for the server to match the client's reply
#: reader (Fast DDS waits 100 ms for it, then drops the reply: ros2/rmw_fastrtps#390).
CLIENT_SETTLE_S = 0.3


class StackClient:
    """Talks to the simulator and the planner from any (non-ROS) program."""

    def __init__(self, name: str = "microdubins_client", use_sim_time: bool = True,
                 latched_goals: bool = False, namespace: str = "") -> None:
        """``latched_goals``: publish goals with :data:`~microdubins_ros.nodes.qos.GOAL_LATCHED`
        (the one-shot tools: a late recorder still gets the last goal), else as RViz does.
        ``namespace``: the stack's (``/lab1``; its clock and diagnostics too, ``core/names``)."""
        self.goal_qos = qos.GOAL_LATCHED if latched_goals else qos.GOAL
        self.namespace = check_namespace(namespace)
        self.context = Context()
        rclpy.init(context=self.context, args=[], signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        rules = ros_args(self.namespace)
        self.node = Node(name, context=self.context, cli_args=["--ros-args", *rules] if rules else None,
                         parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])
        self.created = time.monotonic()   # (how long this node has had to discover the graph)
        self._cv = threading.Condition()
        self.poses: Poses | None = None
        self.event_poses: list[Poses] = []
        self.diagnostics: list[dict[str, str]] = []
        self.applied: list[tuple[int, float]] = []
        n = self.node
        n.create_subscription(PoseArray, "robots/poses", self._on_poses, qos.STATE, raw=True)
        n.create_subscription(PoseArray, "robots/poses_at_events", self._on_event, qos.EVENTS, raw=True)
        n.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos.DIAGNOSTICS)
        n.create_subscription(MagneticField, "field/applied", self._on_applied, qos.EVENTS)
        self.goal_pub = n.create_publisher(PoseStamped, "goal_pose", self.goal_qos)
        self.point_pub = n.create_publisher(PointStamped, "clicked_point", self.goal_qos)
        self._fleet_pub = None
        self._robot_pubs: dict[str, Publisher] = {}
        self._clients: dict[tuple[str, type], Client] = {}
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(n)
        self._thread = spin_in_background(self.executor, self.context)

    # -- callbacks ---------------------------------------------------------------------------
    @staticmethod
    def _decode(data: bytes) -> Poses:
        t, _, p = decode_pose_array(data)
        return Poses(t, p[:, :2].copy(), yaw_from_quaternion(p[:, 3:7]))

    def _on_poses(self, data: bytes) -> None:
        with self._cv:
            p = self._decode(data)
            if self.poses is None or p.stamp_ns >= self.poses.stamp_ns:
                self.poses = p
            self._cv.notify_all()

    def _on_event(self, data: bytes) -> None:
        with self._cv:
            self.event_poses.append(self._decode(data))
            self._cv.notify_all()

    def _on_diag(self, msg: DiagnosticArray) -> None:
        with self._cv:
            for st in msg.status:
                if st.name == "microdubins/planner":
                    self.diagnostics.append({kv.key: kv.value for kv in st.values})
            del self.diagnostics[:-2000]
            self._cv.notify_all()

    def _on_applied(self, msg: MagneticField) -> None:
        with self._cv:
            self.applied.append((stamp_ns(msg.header.stamp), float(msg.magnetic_field.z)))
            self._cv.notify_all()

    # -- waiting -----------------------------------------------------------------------------
    def wait_for(self, predicate: Callable[[], T], timeout: float) -> T | None:
        """Wait until ``predicate()`` (called under the lock) is truthy; its value, or None."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                v = predicate()
                if v:
                    return v
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cv.wait(min(left, 0.1))

    def wait_ready(self, timeout: float = 20.0) -> bool:
        """Poses flowing, clock running, and a planner subscribed to goals."""
        ok = self.wait_for(lambda: self.poses is not None and self.diagnostics, timeout)
        deadline = time.monotonic() + timeout
        while ok and self.goal_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        while ok and self.node.get_clock().now().nanoseconds == 0 and time.monotonic() < deadline:
            time.sleep(0.02)
        return bool(ok) and self.goal_pub.get_subscription_count() > 0

    def verdict(self, goal_id: str, timeout: float,
                states: tuple[str, ...] = TERMINAL_STATES) -> dict[str, str] | None:
        """The first diagnostics of ``goal_id`` in one of ``states`` (None on timeout)."""
        def find() -> dict[str, str] | None:
            for d in self.diagnostics:
                if d.get("goal_id") == goal_id and d.get("state") in states:
                    return d
            return None
        return self.wait_for(find, timeout)

    # -- actions -----------------------------------------------------------------------------
    def _stamp(self) -> int:
        """A unique goal stamp: sim now (or wall time before any /clock), strictly increasing."""
        t = self.node.get_clock().now().nanoseconds or time.time_ns()
        self._last = max(t, getattr(self, "_last", 0) + 1)
        return self._last

    def goal_publisher(self, robot: str | None = None):
        """The publisher of goals for ``robot`` (``/goal_pose`` when None), created on first use.

        A new ``/<robot>/goal`` publisher waits up to 5 s for a subscriber to match.
        """
        if robot is None:
            return self.goal_pub
        if robot not in self._robot_pubs:
            self._robot_pubs[robot] = self.node.create_publisher(PointStamped, f"{robot}/goal", self.goal_qos)
            deadline = time.monotonic() + 5.0
            while self._robot_pubs[robot].get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
        return self._robot_pubs[robot]

    def fleet_goal_publisher(self):
        """The publisher of fleet goals on ``/robots/goals``, created on first use (then waits up to
        5 s for a subscriber to match)."""
        if self._fleet_pub is None:
            self._fleet_pub = self.node.create_publisher(PoseArray, FLEET_GOAL_TOPIC[1:], self.goal_qos)
            deadline = time.monotonic() + 5.0
            while self._fleet_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
                time.sleep(0.02)
        return self._fleet_pub

    def send_fleet_goal(self, targets: Sequence[tuple[float, float]], frame_id: str = "map") -> str:
        """Publish a fleet goal (a PoseArray on /robots/goals, one target per addressed robot, in
        the planner's ``fleet_robots`` order); its goal_id.

        Raises LookupError if no planner subscribes to /robots/goals within 5 s.
        """
        pub = self.fleet_goal_publisher()
        if pub.get_subscription_count() == 0:
            raise LookupError(f"nobody subscribes to {resolve(FLEET_GOAL_TOPIC, self.namespace)}: no planner running?")
        msg = PoseArray()
        for x, y in targets:
            pose = Pose()
            pose.position.x, pose.position.y = float(x), float(y)
            pose.orientation.w = 1.0
            msg.poses.append(pose)
        to_stamp(self._stamp(), msg.header.stamp)
        msg.header.frame_id = frame_id
        self._match_subscribers(pub)
        pub.publish(msg)
        return f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"

    def _match_subscribers(self, publisher, timeout: float = 2.0) -> None:
        """Wait (``timeout`` s at most) until ``publisher`` matched every subscription the graph
        shows on its topic: a volatile reader (a recorder that subscribed before this publisher
        existed, from another publisher's QoS) that matches after the goal went out never gets it."""
        deadline = time.monotonic() + timeout
        while publisher.get_subscription_count() < len(self.node.get_subscriptions_info_by_topic(
                publisher.topic_name)) and time.monotonic() < deadline:
            time.sleep(0.02)

    def wait_delivered(self, publisher, timeout: float = 5.0) -> bool:
        """Wait until every matched subscriber acknowledged what ``publisher`` sent (a reliable
        message is lost if the process exits first); False on timeout."""
        from rclpy.duration import Duration
        return publisher.wait_for_all_acked(Duration(nanoseconds=int(timeout * 1e9)))

    def recorders(self) -> set[tuple[str, str]]:
        """(namespace, name) of the bag recorders on the graph: the nodes that offer a
        ``split_bagfile`` service (this package's recorder and rosbag2's); with a namespace,
        those in it (another rig's recorder does not record this stack's topics)."""
        return self._recorders_and_unknown()[0]

    def _recorders_and_unknown(self) -> tuple[set[tuple[str, str]], set[tuple[str, str]], tuple[int, int]]:
        """(the recorders, the nodes in this namespace whose services are not discovered yet: a
        node's name is known before its endpoints, so any of them may still be a recorder; the
        number of nodes on the graph and of services of this namespace's nodes: a node's services
        come in over time on a loaded machine, its ``split_bagfile`` maybe after the others)."""
        found, unknown, count = set(), set(), 0
        me = (self.node.get_namespace(), self.node.get_name())
        nodes = self.node.get_node_names_and_namespaces()
        for name, namespace in nodes:
            if namespace != (self.namespace or "/") or (namespace, name) == me:
                continue    # another rig's recorder records not this stack's topics
            try:
                services = self.node.get_service_names_and_types_by_node(name, namespace)
            except Exception:  # noqa: BLE001 - gone meanwhile, or not in the graph cache yet: unknown
                unknown.add((namespace, name))
                continue
            count += len(services)
            if not services:
                unknown.add((namespace, name))
            elif any(srv.rsplit("/", 1)[-1] == "split_bagfile" for srv, _ in services):
                found.add((namespace, name))
        return found, unknown, (len(nodes), count)

    def wait_recorded(self, publisher, timeout: float = 6.0) -> set[str]:
        """Keep a latched goal ``publisher`` alive until every recorder on the graph subscribes
        to its topic and acknowledged the goal (a recorder discovers a new topic on its next
        graph poll, after the goal went out); the recorders that did not by ``timeout`` [s] (e.g.
        one that does not record this topic), empty when all did.  The graph is trusted once this
        node has looked for ``RECORDER_DISCOVERY_S``, every node it sees has its services
        discovered (a loaded machine may take longer: a node's services come after its name) and
        no new node or service appeared for ``GRAPH_SETTLED_S``; until then an empty or partial
        list of recorders is not taken as the whole."""
        from rclpy.duration import Duration
        deadline = max(time.monotonic() + timeout, self.created + RECORDER_DISCOVERY_S + 0.5)
        nodes: tuple[int, int] = (-1, -1)
        changed = time.monotonic()
        while True:
            recorders, unknown, seen = self._recorders_and_unknown()
            subscribers = {(info.node_namespace, info.node_name)
                           for info in self.node.get_subscriptions_info_by_topic(publisher.topic_name)}
            if seen != nodes:
                nodes, changed = seen, time.monotonic()
            settled = time.monotonic() - self.created >= RECORDER_DISCOVERY_S and not unknown \
                and time.monotonic() - changed >= GRAPH_SETTLED_S
            expired = time.monotonic() >= deadline
            if recorders <= subscribers and (settled or expired):
                left = max(0.0, deadline - time.monotonic())
                if publisher.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))):
                    return set()
                return {resolve(name, ns) for ns, name in recorders}
            if expired:
                return {resolve(name, ns) for ns, name in recorders - subscribers}
            time.sleep(0.02)

    def node_subscribes(self, node_name: str, topics: list[str]) -> bool:
        """True when the graph shows ``node_name`` subscribed to every topic of ``topics``."""
        return all(any(info.node_name == node_name
                       for info in self.node.get_subscriptions_info_by_topic(resolve(topic, self.namespace)))
                   for topic in topics)

    def send_goal(self, x: float, y: float, robot: str | None = None, frame_id: str = "map") -> str:
        """Publish a goal (PoseStamped on /goal_pose, or PointStamped on /<robot>/goal); its goal_id.

        Raises LookupError if no planner subscribes to /<robot>/goal within 5 s.
        """
        t = self._stamp()
        pub = self.goal_publisher(robot)
        if robot is None:
            msg = PoseStamped()
            msg.pose.position.x, msg.pose.position.y = float(x), float(y)
            msg.pose.orientation.w = 1.0
        else:
            msg = PointStamped()
            msg.point.x, msg.point.y = float(x), float(y)
            if pub.get_subscription_count() == 0:
                raise LookupError(f"nobody subscribes to {pub.topic_name}: unknown robot {robot!r}?")
        to_stamp(t, msg.header.stamp)
        msg.header.frame_id = frame_id
        self._match_subscribers(pub)
        pub.publish(msg)
        return f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"

    def send_point(self, x: float, y: float, frame_id: str = "map") -> str:
        """Publish a PointStamped on /clicked_point (RViz "Publish Point"); its goal_id."""
        msg = PointStamped()
        msg.point.x, msg.point.y = float(x), float(y)
        to_stamp(self._stamp(), msg.header.stamp)
        msg.header.frame_id = frame_id
        self._match_subscribers(self.point_pub)
        self.point_pub.publish(msg)
        return f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}"

    def call(self, service: str, kind=Trigger, data: bool | None = None, timeout: float = 10.0):
        """Call a Trigger or SetBool service; the response, or None on timeout.

        Service clients are kept, so only the first call to a service waits for discovery, and
        then ``CLIENT_SETTLE_S`` more: Fast DDS drops a reply (after 100 ms) to a client whose
        reply reader the server has not matched yet.  A SetBool request (setting a state: the same
        again changes nothing) is sent once more if half the timeout brought no answer.
        """
        key = (service, kind)
        cli = self._clients.get(key)
        fresh = cli is None
        if cli is None:
            cli = self._clients[key] = self.node.create_client(kind, resolve(service, self.namespace))
        deadline = time.monotonic() + timeout
        if not cli.wait_for_service(timeout_sec=timeout):
            return None
        if fresh:
            time.sleep(CLIENT_SETTLE_S)
        req = kind.Request()
        if data is not None:
            req.data = data
        attempts = 2 if kind is SetBool else 1
        for k in range(attempts):
            fut = cli.call_async(req)
            until = deadline if k == attempts - 1 else time.monotonic() + (deadline - time.monotonic()) / 2
            while not fut.done() and time.monotonic() < until:
                time.sleep(0.002)
            if fut.done():
                return fut.result()
        return None

    def close(self) -> None:
        """Stop spinning and shut the private context down."""
        try:
            self.context.try_shutdown()
        finally:
            self._thread.join(timeout=2.0)
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()

    def __enter__(self) -> StackClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


__all__ = ["FLEET_GOAL_TOPIC", "StackClient", "Poses", "SetBool", "Trigger", "spin_in_background"]
