"""List the bundled launch configs: `microdubins launch NAME` starts one by its name.

One line each: the name, then the first line of its header comment.
"""
from __future__ import annotations

import argparse

from ..launch import bundled_config, bundled_configs


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-p", "--paths", action="store_true",
                        help="print each config's full path instead of its description")


def run(args: argparse.Namespace) -> int:
    found = bundled_configs()
    width = max((len(name) for name in found), default=0)
    for name, about in found.items():
        print(f"{name:<{width}}  {bundled_config(name) if args.paths else about}".rstrip())
    return 0
