"""What the graph verbs share (``topic``, ``service``, ``node``): their node, discovery waits,
names as the graph spells them."""
from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any, TypeVar

from .tool_args import UsageError, positive_float, ros_env

T = TypeVar("T")


def add_wait_argument(parser: argparse.ArgumentParser, default: float, what: str) -> None:
    """``--wait S`` (ros2's ``--spin-time`` too): seconds of discovery before giving up on ``what``."""
    parser.add_argument("--wait", "--spin-time", dest="wait", type=positive_float, default=default,
                        metavar="S", help=f"seconds of discovery to wait for {what} (default {default:g})")
    parser.add_argument("--no-daemon", action="store_true",
                        help="accepted for ros2's sake: there is no daemon, discovery is direct")


def open_node(name: str) -> tuple[Any, Any]:
    """(context, node) of a verb: DDS on loopback (``ros_env``), the shared short-lived node."""
    ros_env()
    from rclpy.validate_node_name import validate_node_name

    from .graph import make_node
    try:
        validate_node_name(name)
    except Exception:  # noqa: BLE001 - rclpy's InvalidNodeNameException
        raise UsageError(f"invalid node name: {name!r}") from None
    return make_node(name)


def close_node(ctx: Any, node: Any) -> None:
    """Destroy ``node`` and shut its context down."""
    node.destroy_node()
    ctx.try_shutdown()


def wait_for(find: Callable[[], T | None], seconds: float, interval: float = 0.05) -> T | None:
    """Poll ``find()`` until it gives something other than None (or ``seconds`` passed)."""
    deadline = time.monotonic() + seconds
    while True:
        found = find()
        if found is not None or time.monotonic() >= deadline:
            return found
        time.sleep(interval)


def full_name(name: str, namespace: str) -> str:
    """A node's full name: ``/ns/name``, ``/name`` in the root namespace."""
    return f"{namespace.rstrip('/')}/{name}"


def resolve(node: Any, name: str, service: bool = False) -> str:
    """``name`` fully qualified by ``node`` (a relative name in the node's namespace);
    UsageError for a name ROS refuses."""
    what = "service" if service else "topic"
    try:
        return str(node.resolve_service_name(name) if service else node.resolve_topic_name(name))
    except Exception:  # noqa: BLE001 - rclpy's InvalidTopicNameException / InvalidServiceNameException
        raise UsageError(f"invalid {what} name: {name!r}") from None
