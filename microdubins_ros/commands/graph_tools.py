"""What the graph verbs share (``topic``, ``service``, ``node``): their node, discovery waits,
names as the graph spells them, and the stack namespace.

The namespace is the shared ``--namespace`` of every tool (``tool_args.add_namespace_argument``,
issue 22 item 1): :func:`add_namespace` adds it where that helper exists, :func:`open_node` puts
the verb's node in it and :func:`resolve` reads names in it (``core.names.resolve``: ``/robots/poses``
and ``robots/poses`` in ``/lab1`` are ``/lab1/robots/poses``). Without it (``args.namespace``
unset or ``""``) names are ROS's own: relative ones in the node's namespace.
"""
from __future__ import annotations

import argparse
import importlib
import time
from collections.abc import Callable
from typing import Any, TypeVar

from . import tool_args
from .tool_args import UsageError, positive_float, ros_env

T = TypeVar("T")


def add_wait_argument(parser: argparse.ArgumentParser, default: float, what: str) -> None:
    """``--wait S`` (ros2's ``--spin-time`` too): seconds of discovery before giving up on ``what``."""
    parser.add_argument("--wait", "--spin-time", dest="wait", type=positive_float, default=default,
                        metavar="S", help=f"seconds of discovery to wait for {what} (default {default:g})")
    parser.add_argument("--no-daemon", action="store_true",
                        help="accepted for ros2's sake: there is no daemon, discovery is direct")
    add_namespace(parser)


def add_namespace(parser: argparse.ArgumentParser) -> None:
    """The tools' shared ``--namespace NS`` (``tool_args.add_namespace_argument``), where it exists."""
    shared = getattr(tool_args, "add_namespace_argument", None)
    if shared is not None:
        shared(parser)


def namespace_of(args: argparse.Namespace) -> str:
    """The stack namespace given (``--namespace``), ``""`` for none."""
    return str(getattr(args, "namespace", "") or "")


def inside(name: str, namespace: str) -> bool:
    """Whether a full name lies in ``namespace`` (everything does in the root)."""
    return not namespace or name == namespace or name.startswith(namespace.rstrip("/") + "/")


def open_node(name: str, args: argparse.Namespace) -> tuple[Any, Any]:
    """(context, node) of a verb: DDS on loopback (``ros_env``), the shared short-lived node, in
    the stack namespace of ``args``."""
    ros_env()
    from rclpy.validate_node_name import validate_node_name

    from .graph import make_node
    try:
        validate_node_name(name)
    except Exception:  # noqa: BLE001 - rclpy's InvalidNodeNameException
        raise UsageError(f"invalid node name: {name!r}") from None
    namespace = namespace_of(args)
    make: Any = make_node   # make_node(name, namespace) where --namespace exists (a namespace is given then only)
    return make(name, namespace) if namespace else make(name)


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


def resolve(node: Any, name: str, args: argparse.Namespace, service: bool = False) -> str:
    """``name`` fully qualified: in the stack namespace of ``args`` as every tool reads it, else
    by ``node`` (a relative name in its namespace); UsageError for a name ROS refuses."""
    what = "service" if service else "topic"
    namespace = namespace_of(args)
    if namespace:
        name = importlib.import_module("microdubins_ros.core.names").resolve(name, namespace)
    try:
        return str(node.resolve_service_name(name) if service else node.resolve_topic_name(name))
    except Exception:  # noqa: BLE001 - rclpy's InvalidTopicNameException / InvalidServiceNameException
        raise UsageError(f"invalid {what} name: {name!r}") from None


def node_name(text: str, args: argparse.Namespace) -> str:
    """A node's full name as given (``planner``, ``/planner``), in the stack namespace of ``args``."""
    namespace = namespace_of(args)
    if namespace:
        return str(importlib.import_module("microdubins_ros.core.names").resolve(text, namespace))
    return "/" + text.lstrip("/")
