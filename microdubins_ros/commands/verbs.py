"""Commands made of verbs, as ros2's are (``topic pub``, ``service call``, ``node list``).

A command module lists its verbs (name -> module with ``add_arguments(parser)`` and
``run(args) -> int``) and calls :func:`add_verbs` from its own ``add_arguments``; its ``run``
is :func:`run_verb`. Each verb's parser is of the command's parser class (one-line errors)
and sets ``_prog`` (``microdubins topic pub``) for the error line ``cli`` prints.
"""
from __future__ import annotations

import argparse
import importlib
from typing import Any


def add_verbs(parser: argparse.ArgumentParser, verbs: dict[str, str]) -> None:
    """One sub-parser per verb, its options from the verb module."""
    sub = parser.add_subparsers(dest="verb", required=True, metavar="VERB",
                                parser_class=type(parser))
    for name, module_name in verbs.items():
        module = importlib.import_module(module_name)
        doc = (module.__doc__ or "").strip().splitlines()
        p = sub.add_parser(name, help=doc[0] if doc else None, description=module.__doc__,
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        module.add_arguments(p)
        p.set_defaults(_verb_run=module.run, _prog=p.prog)


def run_verb(args: argparse.Namespace) -> Any:
    """Run the verb chosen on the command line."""
    return args._verb_run(args)
