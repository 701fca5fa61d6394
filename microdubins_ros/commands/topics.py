"""List the topics of the running graph (like `ros2 topic list`: -t types, -c count, -v details)."""
from __future__ import annotations

import argparse

from ..bag.selection import is_hidden
from ..core.names import strip
from .tool_args import add_namespace_argument, positive_float, ros_env


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-t", "--show-types", action="store_true",
                        help="also show each topic's type: NAME [TYPE]")
    parser.add_argument("-c", "--count-topics", action="store_true",
                        help="only print the number of topics discovered")
    parser.add_argument("--include-hidden-topics", action="store_true",
                        help="also list hidden topics (a name token starting with _)")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="published and subscribed topics with their types and "
                             "publisher/subscriber counts")
    parser.add_argument("--wait", "--spin-time", dest="wait", type=positive_float, default=2.0,
                        metavar="S",
                        help="seconds of discovery before listing (default 2)")
    parser.add_argument("--no-daemon", action="store_true",
                        help="accepted for ros2's sake: there is no daemon, discovery is direct")
    parser.add_argument("--no-types", action="store_true", help=argparse.SUPPRESS)  # old default
    add_namespace_argument(parser)   # only the topics inside NS (full names)


def verbose_text(rows: list[tuple[str, list[str], int, int]], publishers: bool) -> str:
    """``ros2 topic list -v``'s block: a heading, then `` * NAME [TYPES] N publisher(s)``."""
    kind = "publisher" if publishers else "subscriber"
    lines = [("Published" if publishers else "Subscribed") + " topics:"]
    for name, types, pubs, subs in rows:
        n = pubs if publishers else subs
        if n:
            lines.append(f" * {name} [{', '.join(types)}] {n} {kind}{'s' if n > 1 else ''}")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    ros_env()
    from .graph import discover, make_node
    ctx, node = make_node("microdubins_topics", args.namespace)
    try:
        topics = {n: t for n, t in discover(node, args.wait).items() if strip(n, args.namespace) is not None}
        if not args.include_hidden_topics:
            topics = {n: t for n, t in topics.items() if not is_hidden(n)}
        rows = [(name, topics[name],
                 node.count_publishers(name) if args.verbose else 0,
                 node.count_subscribers(name) if args.verbose else 0) for name in sorted(topics)]
    finally:
        node.destroy_node()
        ctx.try_shutdown()
    if args.count_topics:
        print(len(rows))
    elif args.verbose and rows:
        print(verbose_text(rows, True))
        print(verbose_text(rows, False))
    else:
        for name, types, _, _ in rows:
            print(f"{name} [{', '.join(types)}]" if args.show_types else name)
    return 0
