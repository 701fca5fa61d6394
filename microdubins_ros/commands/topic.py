"""Topics of the running graph, as ``ros2 topic``: pub, hz, info (and list, echo).

  microdubins topic pub TOPIC TYPE [YAML] [--once | -t N] [-r HZ]   publish messages
  microdubins topic hz TOPIC [TOPIC ...] [-w N]                      measure the publishing rate
  microdubins topic info [-v] TOPIC                                  type, counts, endpoints' QoS
  microdubins topic list ..., topic echo ...                         the same as `topics`, `echo`
"""
from __future__ import annotations

import argparse
from typing import Any

from .verbs import add_verbs, run_verb

VERBS = {"pub": "microdubins_ros.commands.topic_pub", "hz": "microdubins_ros.commands.topic_hz",
         "info": "microdubins_ros.commands.topic_info", "list": "microdubins_ros.commands.topics",
         "echo": "microdubins_ros.commands.echo"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_verbs(parser, VERBS)


def run(args: argparse.Namespace) -> Any:
    return run_verb(args)
