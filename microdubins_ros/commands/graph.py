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


_SRV_PARTS = ("_Event", "_Request", "_Response")


def import_type(type_name: str) -> Any:
    """Message class of ``pkg/msg/Type`` (also ``pkg/Type``, and a service's
    ``pkg/srv/Name_Event`` / ``_Request`` / ``_Response``: rclpy's ``pkg.srv.Name.Event``...)
    via importlib; UsageError if it is not a type name or not installed."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] not in ("msg", "srv"):
        raise UsageError(f"not a message type: {type_name!r}")
    package, kind, name = parts
    try:
        module = importlib.import_module(f"{package}.{kind}")
        if kind == "srv":
            for suffix in _SRV_PARTS:
                if name.endswith(suffix) and not hasattr(module, name):
                    return getattr(getattr(module, name[:-len(suffix)]), suffix[1:])
        cls = getattr(module, name)
    except (ImportError, AttributeError, ValueError):
        raise UsageError(f"message type {type_name!r} is not installed") from None
    if not hasattr(cls, "get_fields_and_field_types"):
        raise UsageError(f"not a message type: {type_name!r}")
    return cls
