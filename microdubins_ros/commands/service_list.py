"""List the services of the running graph, as ``ros2 service list`` does (-t types, -c count)."""
from __future__ import annotations

import argparse

from ..bag.selection import is_hidden
from .graph_tools import add_wait_argument


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-t", "--show-types", action="store_true", help="also each service's type: NAME [TYPE]")
    parser.add_argument("-c", "--count-services", action="store_true", help="only the number of services")
    parser.add_argument("--include-hidden-services", action="store_true",
                        help="also hidden services (a name part starting with _)")
    add_wait_argument(parser, 2.0, "services (all of this time: discovery is gradual)")


def run(args: argparse.Namespace) -> int:
    from .graph_tools import close_node, inside, namespace_of, open_node, wait_for
    ctx, node = open_node("microdubins_service_list", args)
    try:
        seen: dict[str, list[str]] = {}

        def gather() -> None:
            seen.update(node.get_service_names_and_types())
        wait_for(gather, args.wait)
        own = node.get_fully_qualified_name() + "/"     # this tool's own type-description service
    finally:
        close_node(ctx, node)
    names = sorted(n for n in seen if (args.include_hidden_services or not is_hidden(n))
                   and inside(n, namespace_of(args)) and not n.startswith(own))   # --namespace NS: NS's only
    if args.count_services:
        print(len(names))
    for name in [] if args.count_services else names:
        print(f"{name} [{', '.join(seen[name])}]" if args.show_types else name)
    return 0
