"""Print the messages on a topic as YAML-like text (like `ros2 topic echo`); type from the graph."""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from .tool_args import count, positive_float, ros_env
from ..cli import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("topic", help="topic name, e.g. /robots/poses")
    parser.add_argument("--once", action="store_true", help="print one message and exit")
    parser.add_argument("--wait", type=positive_float, default=5.0,
                        help="seconds to wait for the topic to appear (default 5)")
    parser.add_argument("--timeout", type=positive_float, help="exit 1 if nothing arrives in this time [s]")
    parser.add_argument("--max-items", type=count, default=16,
                        help="show at most this many items of a sequence (0 = all; default 16)")


def to_yaml(value: Any, indent: int = 0, max_items: int = 16) -> list[str]:
    """Lines of a ROS message, list or scalar in the style of `ros2 topic echo`."""
    pad = "  " * indent
    if hasattr(value, "get_fields_and_field_types"):
        lines = []
        for name in value.get_fields_and_field_types():
            v = getattr(value, name)
            if hasattr(v, "get_fields_and_field_types") or (_is_seq(v) and len(v) and
                                                              hasattr(v[0], "get_fields_and_field_types")):
                lines.append(f"{pad}{name}:")
                lines += to_yaml(v, indent + 1, max_items)
            else:
                lines.append(f"{pad}{name}: {_scalar(v, max_items)}")
        return lines
    if _is_seq(value):
        items = list(value)
        shown = items if max_items <= 0 else items[:max_items]
        lines = []
        for item in shown:
            sub = to_yaml(item, indent + 1, max_items)
            lines.append(f"{pad}- {sub[0].lstrip()}")
            lines += sub[1:]
        if len(shown) < len(items):
            lines.append(f"{pad}- '...' # {len(items) - len(shown)} more")
        return lines
    return [f"{pad}{_scalar(value, max_items)}"]


def _is_seq(v: Any) -> bool:
    return isinstance(v, (list, tuple)) or (hasattr(v, "tolist") and not isinstance(v, (str, bytes)))


def _scalar(v: Any, max_items: int) -> str:
    if _is_seq(v):
        items = list(v.tolist() if hasattr(v, "tolist") else v)
        tail = ", ..." if max_items > 0 and len(items) > max_items else ""
        items = items if max_items <= 0 else items[:max_items]
        return "[" + ", ".join(_scalar(i, 0) for i in items) + tail + "]"
    if isinstance(v, str):
        return repr(v) if v == "" or v.strip() != v or ":" in v else v
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bytes):  # byte / uint8 fields (e.g. DiagnosticStatus.level) as numbers
        return str(v[0]) if len(v) == 1 else "[" + ", ".join(str(b) for b in v) + "]"
    return str(v)


def run(args: argparse.Namespace) -> int:
    ros_env()
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from .graph import import_type, make_node
    topic = args.topic if args.topic.startswith("/") else "/" + args.topic
    ctx, node = make_node("microdubins_echo")
    executor = SingleThreadedExecutor(context=ctx)
    try:
        deadline = time.monotonic() + args.wait
        types: list[str] = []
        while not types and time.monotonic() < deadline:
            types = dict(node.get_topic_names_and_types()).get(topic, [])
            time.sleep(0.05)
        if not types:
            raise UsageError(f"topic {topic} not found within {args.wait:g} s")
        cls = import_type(types[0])
        infos = node.get_publishers_info_by_topic(topic)
        reliable = bool(infos) and all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = bool(infos) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        profile = QoSProfile(depth=10,
                             reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        got: list[Any] = []

        def on_msg(msg: Any) -> None:
            got.append(msg)
            sys.stdout.write("\n".join(to_yaml(msg, 0, args.max_items)) + "\n---\n")
            sys.stdout.flush()

        node.create_subscription(cls, topic, on_msg, profile)
        executor.add_node(node)
        start = time.monotonic()
        while ctx.ok():
            executor.spin_once(timeout_sec=0.1)
            if args.once and got:
                return 0
            if args.timeout and not got and time.monotonic() - start > args.timeout:
                print(f"microdubins echo: nothing on {topic} within {args.timeout:g} s", file=sys.stderr)
                return 1
        return 0
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        ctx.try_shutdown()

