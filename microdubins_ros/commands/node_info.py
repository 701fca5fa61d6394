"""Print a node's endpoints, as ``ros2 node info`` does: its subscribers, publishers, service
servers and clients, action servers and clients, each ``NAME: TYPE`` under a heading."""
from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..bag.selection import is_hidden
from .graph_tools import add_wait_argument
from .tool_args import UsageError

HEADINGS = ("Subscribers", "Publishers", "Service Servers", "Service Clients", "Action Servers",
            "Action Clients")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("node", help="full node name, e.g. /planner")
    parser.add_argument("--include-hidden", action="store_true",
                        help="also hidden topics, services and actions")
    add_wait_argument(parser, 5.0, "the node")


def info_text(name: str, sections: Sequence[Sequence[tuple[str, list[str]]]], include_hidden: bool) -> str:
    """``name``, then per heading ``  Heading:`` and ``    NAME: TYPE`` lines (ros2's layout)."""
    lines = [name]
    for heading, entries in zip(HEADINGS, sections, strict=True):
        lines.append(f"  {heading}:")
        shown = [f"    {n}: {', '.join(types)}" for n, types in sorted(entries)
                 if include_hidden or not is_hidden(n)]
        lines += shown or [""]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from rclpy.action import graph as action_graph

    from .graph_tools import close_node, full_name, node_name, open_node, wait_for
    wanted = node_name(args.node, args)
    ctx, node = open_node("microdubins_node_info", args)
    try:
        def find() -> list[tuple[str, str]] | None:
            found = [(n, ns) for n, ns in node.get_node_names_and_namespaces() if full_name(n, ns) == wanted]
            return found or None
        matches = wait_for(find, args.wait)
        if not matches:
            raise UsageError(f"unable to find node {wanted!r} (not on the graph within {args.wait:g} s)")
        if len(matches) > 1:
            print(f'There are {len(matches)} nodes in the graph with the exact name "{wanted}". '
                  "You are seeing information about only one of them.", file=sys.stderr)
        name, namespace = matches[0]
        sections = [node.get_subscriber_names_and_types_by_node(name, namespace),
                    node.get_publisher_names_and_types_by_node(name, namespace),
                    node.get_service_names_and_types_by_node(name, namespace),
                    node.get_client_names_and_types_by_node(name, namespace),
                    action_graph.get_action_server_names_and_types_by_node(node, name, namespace),
                    action_graph.get_action_client_names_and_types_by_node(node, name, namespace)]
    finally:
        close_node(ctx, node)
    print(info_text(wanted, sections, args.include_hidden), end="")
    return 0
