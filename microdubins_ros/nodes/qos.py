"""Every QoS profile of the stack, defined once (see docs/ros-interface.md)."""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

#: /clock: as rclcpp::ClockQoS and rclpy's time source (depth 1, best effort).
CLOCK = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT,
                   durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /robots/poses and /<name>/pose: sensor-like state, latest wins.
STATE = qos_profile_sensor_data
#: Exact event poses and applied-field echoes: reliable so that no switching instant is lost.
EVENTS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /field: a whole schedule is published at once, each command with its future stamp.
FIELD = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: Goals: as the RViz goal tools publish them (reliable, depth 5).
GOAL = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /diagnostics: reliable so that a waiting client sees every verdict.
DIAGNOSTICS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
#: /plan and /<name>/plan: latched, so a late RViz still shows the current plan.
PLAN = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                  durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
