"""Graph helpers of the topics/echo tools: a short-lived node, type lookup and message import."""
from __future__ import annotations

import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .tool_args import UsageError, node_args


def make_node(name: str, namespace: str = "") -> tuple[Context, Node]:
    """A node in a private context (no signal handlers: Ctrl-C raises KeyboardInterrupt), in
    the stack namespace ``namespace`` (``--namespace``; ``tool_args.node_args``)."""
    ctx = Context()
    rclpy.init(context=ctx, args=[], signal_handler_options=SignalHandlerOptions.NO)
    return ctx, Node(name, context=ctx, start_parameter_services=False, cli_args=node_args(namespace) or None)


def discover(node: Node, seconds: float) -> dict[str, list[str]]:
    """Topic names and types seen within ``seconds`` (discovery needs a moment)."""
    deadline = time.monotonic() + seconds
    seen: dict[str, list[str]] = {}
    while True:
        for name, types in node.get_topic_names_and_types():
            seen[name] = types
        if time.monotonic() >= deadline:
            return seen
        time.sleep(0.05)


def import_type(type_name: str) -> Any:
    """Message class of a type name given on the command line or seen on the graph
    (:func:`~microdubins_ros.nodes.messages.message_class`); UsageError if it is not a type
    name or not installed."""
    from ..nodes.messages import TypeNameError, message_class  # numpy and message packages: only when needed
    try:
        return message_class(type_name)
    except TypeNameError:
        raise UsageError(f"not a message type: {type_name!r}") from None
    except ImportError:
        raise UsageError(f"message type {type_name!r} is not installed") from None
