"""Nodes of the running graph, as ``ros2 node``: list, info.

  microdubins node list [-a] [-c]     every node's full name, one a line
  microdubins node info NODE          its subscribers, publishers, service servers and clients
"""
from __future__ import annotations

import argparse
from typing import Any

from .verbs import add_verbs, run_verb

VERBS = {"list": "microdubins_ros.commands.node_list", "info": "microdubins_ros.commands.node_info"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_verbs(parser, VERBS)


def run(args: argparse.Namespace) -> Any:
    return run_verb(args)
