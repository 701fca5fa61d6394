"""Graph helpers of the topics/echo tools: a short-lived node, type lookup and message import."""
from __future__ import annotations

import importlib
import time
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..cli import UsageError


def make_node(name: str) -> tuple[Context, Node]:
    """A node in a private context (no signal handlers: Ctrl-C raises KeyboardInterrupt)."""
    ctx = Context()
    rclpy.init(context=ctx, args=[], signal_handler_options=SignalHandlerOptions.NO)
    return ctx, Node(name, context=ctx, start_parameter_services=False)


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
    """Message class of 'pkg/msg/Type' via importlib."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg":
        raise UsageError(f"not a message type: {type_name!r}")
    try:
        return getattr(importlib.import_module(f"{parts[0]}.msg"), parts[2])
    except (ImportError, AttributeError):
        raise UsageError(f"message type {type_name} is not installed") from None
