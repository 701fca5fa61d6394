"""List the nodes of the running graph, as ``ros2 node list`` does: full names, sorted, one a
line (-a: hidden ones too, -c: only their number; a warning on stderr if two share a name)."""
from __future__ import annotations

import argparse
import sys

from .graph_tools import add_wait_argument

DUPLICATES = ("WARNING: Be aware that there are nodes in the graph that share an exact name, "
              "which can have unintended side effects.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-a", "--all", action="store_true", help="also hidden nodes (a name starting with _)")
    parser.add_argument("-c", "--count-nodes", action="store_true", help="only the number of nodes")
    add_wait_argument(parser, 2.0, "nodes (all of this time: discovery is gradual)")


def node_names(pairs: list[tuple[str, str]], include_hidden: bool, own: str, namespace: str = "") -> list[str]:
    """Sorted full names of (name, namespace) pairs, without hidden ones unless asked, without
    this tool's own node ``own`` and (a stack ``namespace``) those outside it; duplicates kept."""
    from .graph_tools import full_name, inside
    return sorted(full_name(n, ns) for n, ns in pairs
                  if n and (include_hidden or not n.startswith("_")) and full_name(n, ns) != own
                  and inside(full_name(n, ns), namespace))


def run(args: argparse.Namespace) -> int:
    from .graph_tools import close_node, namespace_of, open_node, wait_for
    ctx, node = open_node("microdubins_node_list", args)
    try:
        pairs: list[tuple[str, str]] = []

        def gather() -> None:
            pairs[:] = node.get_node_names_and_namespaces()
        wait_for(gather, args.wait)
        names = node_names(pairs, args.all, node.get_fully_qualified_name(), namespace_of(args))
    finally:
        close_node(ctx, node)
    if args.count_nodes:
        print(len(names))
    elif names:
        if len(set(names)) < len(names):
            print(DUPLICATES, file=sys.stderr)
        print("\n".join(names))
    return 0
