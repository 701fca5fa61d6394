"""Print a service's type, as ``ros2 service type`` does (one line per type)."""
from __future__ import annotations

import argparse

from .graph_tools import add_wait_argument
from .tool_args import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("service", help="service name, e.g. /reset")
    add_wait_argument(parser, 5.0, "the service")


def run(args: argparse.Namespace) -> int:
    from .graph_tools import close_node, open_node, resolve, wait_for
    ctx, node = open_node("microdubins_service_type", args)
    try:
        name = resolve(node, args.service, args, service=True)
        types = wait_for(lambda: dict(node.get_service_names_and_types()).get(name), args.wait)
    finally:
        close_node(ctx, node)
    if not types:
        raise UsageError(f"unknown service {name} (not on the graph within {args.wait:g} s)")
    print("\n".join(types))
    return 0
