"""List the topics of the running graph with their types (like `ros2 topic list -t`)."""
from __future__ import annotations

import argparse

from .tool_args import positive_float, ros_env


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--wait", type=positive_float, default=2.0,
                        help="seconds of discovery before listing (default 2)")
    parser.add_argument("--no-types", action="store_true", help="names only")


def run(args: argparse.Namespace) -> int:
    ros_env()
    from .graph import discover, make_node
    ctx, node = make_node("microdubins_topics")
    try:
        topics = discover(node, args.wait)
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    for name in sorted(topics):
        print(name if args.no_types else f"{name} [{', '.join(topics[name])}]")
    return 0
