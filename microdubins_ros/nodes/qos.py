"""Every QoS profile of the stack, defined once (see docs/ros-interface.md), and the conversion
between rclpy's profiles and the bag layer's (recorded, replayed and graph-matched topics)."""
from __future__ import annotations

from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

from ..bag import qos as bag_qos

#: /clock: as rclcpp::ClockQoS and rclpy's time source (depth 1, best effort).  Stays best
#: effort: every ROS node on sim time subscribes with exactly this, a late tick is worthless
#: (the next one supersedes it) and a reliable writer would retransmit stale time.
CLOCK = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /robots/poses and /<name>/pose: robot state, reliable like turtlesim's pose, Gazebo's odometry
#: bridges and Nav2's plan, so both a tutorial-default (reliable) subscriber and a sensor-data
#: (best-effort) one match; keep_last with a small depth: the latest wins, and a reliable reader
#: that falls behind does not hold the simulator back (the full history drops its oldest sample;
#: measured in docs/benchmarks.md, "Simulator QoS").
STATE_DEPTH = 5
STATE = QoSProfile(depth=STATE_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: Exact event poses and applied-field echoes: reliable so that no switching instant is lost.
EVENTS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /field, publishers: a whole schedule is published at once, each command with its future
#: stamp; the writer asserts its liveliness automatically (lease FIELD_LEASE_S), a deadman: when
#: its process dies, whoever applies the field notices within about one applier lease (Fast DDS
#: measures the reader's requested lease: docs/benchmarks.md, "Field driver").  0.05 s, so that
#: an applier may request as little as FIELD_DRIVER_LEASE_S.
FIELD_LEASE_S = 0.05
#: Every command of a plan must fit the /field history at once: a reliable keep_last writer
#: overwrites samples its readers have not acknowledged yet, so a longer plan published in one
#: burst would lose its first commands (fleet walks can have hundreds of segments); the
#: planner refuses a plan with more commands than this.
FIELD_DEPTH = 1000
FIELD = QoSProfile(depth=FIELD_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST,
                   liveliness=LivelinessPolicy.AUTOMATIC,
                   liveliness_lease_duration=Duration(nanoseconds=int(FIELD_LEASE_S * 1e9)))
#: /field, the simulator: requests a 0.5 s lease, so a publisher that goes
#: away (or never offers a lease ≤ 0.5 s: incompatible QoS) cannot leave the field on.
FIELD_APPLIER_LEASE_S = 0.5
FIELD_APPLIER = QoSProfile(depth=FIELD_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST,
                           liveliness=LivelinessPolicy.AUTOMATIC,
                           liveliness_lease_duration=Duration(nanoseconds=int(FIELD_APPLIER_LEASE_S * 1e9)))
#: /field, the coil driver: requests 0.15 s, so that field 0 is written within 200 ms of the
#: commander's death (3 writer leases: no false alarm from one late assertion).
FIELD_DRIVER_LEASE_S = 0.15
FIELD_DRIVER = QoSProfile(depth=FIELD_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST,
                          liveliness=LivelinessPolicy.AUTOMATIC,
                          liveliness_lease_duration=Duration(nanoseconds=int(FIELD_DRIVER_LEASE_S * 1e9)))
#: Goals: as the RViz goal tools publish them (reliable, depth 5).
GOAL = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: The planner's goal subscriptions: the same policies (so they match every goal tool), a deeper
#: queue: a burst of goals is not dropped before the planner has seen (and answered) each one.
GOAL_INTAKE = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /diagnostics: reliable so that a waiting client sees every verdict.
DIAGNOSTICS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /map: as Nav2's map_server publishes it (reliable, transient local), so RViz's Map display and
#: any map consumer that comes late still get the arena.
MAP = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
#: /plan and /<name>/plan: latched, so a late RViz still shows the current plan.
PLAN = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


def _name(enum_value: Any) -> str:
    return enum_value.name.lower()


def qos_from_rclpy(profile: QoSProfile) -> bag_qos.QosProfile:
    """An offered rclpy profile (from the graph) as the bag layer's QosProfile."""
    return bag_qos.QosProfile(
        history=_name(profile.history), depth=int(profile.depth),
        reliability=_name(profile.reliability), durability=_name(profile.durability),
        deadline=bag_qos.Duration.from_ns(profile.deadline.nanoseconds),
        lifespan=bag_qos.Duration.from_ns(profile.lifespan.nanoseconds),
        liveliness=_name(profile.liveliness),
        liveliness_lease_duration=bag_qos.Duration.from_ns(profile.liveliness_lease_duration.nanoseconds),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions))


def _duration(value: bag_qos.Duration) -> Duration:
    return Duration() if value.to_ns() == 0 or value.is_infinite() else Duration(nanoseconds=value.to_ns())


def qos_to_rclpy(profile: bag_qos.QosProfile) -> QoSProfile:
    """A bag-layer QosProfile as an rclpy QoSProfile ('unknown' history becomes keep_last)."""
    history = HistoryPolicy.KEEP_ALL if profile.history == "keep_all" else HistoryPolicy.KEEP_LAST
    return QoSProfile(
        history=history, depth=max(1, profile.depth),
        reliability=ReliabilityPolicy[profile.reliability.upper()]
        if profile.reliability != "unknown" else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy[profile.durability.upper()]
        if profile.durability != "unknown" else DurabilityPolicy.VOLATILE,
        deadline=_duration(profile.deadline), lifespan=_duration(profile.lifespan),
        liveliness=LivelinessPolicy[profile.liveliness.upper()]
        if profile.liveliness not in ("unknown", "manual_by_node")
        else LivelinessPolicy.SYSTEM_DEFAULT,
        liveliness_lease_duration=_duration(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=profile.avoid_ros_namespace_conventions)


def subscription_qos(publishers: list[Any], depth: int = 10) -> QoSProfile:
    """rosbag2's subscription rule for the graph's ``publishers`` (their ``qos_profile``): reliable
    and transient_local only if every publisher offers them."""
    return qos_to_rclpy(bag_qos.adapt_request([qos_from_rclpy(p.qos_profile) for p in publishers], depth=depth))
