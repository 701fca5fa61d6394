"""Services of the running graph, as ``ros2 service``: call, list, type.

  microdubins service call SERVICE [TYPE] [YAML] [-r HZ]   call once (or at HZ); TYPE from the graph
  microdubins service list [-t] [-c]                        the services, one a line
  microdubins service type SERVICE                          its type
"""
from __future__ import annotations

import argparse
from typing import Any

from .verbs import add_verbs, run_verb

VERBS = {"call": "microdubins_ros.commands.service_call", "list": "microdubins_ros.commands.service_list",
         "type": "microdubins_ros.commands.service_type"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_verbs(parser, VERBS)


def run(args: argparse.Namespace) -> Any:
    return run_verb(args)
