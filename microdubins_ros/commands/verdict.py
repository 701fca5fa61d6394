"""The goal-sending tools' shared parts: ``--wait``/``--timeout``, a client of the running stack,
and the planner's verdict as an exit status."""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from .tool_args import add_namespace_argument, positive_float, ros_env

#: ``--wait``'s exit status when a newer goal replaced this one (0: arrived, 1: failed, cancelled,
#: aborted or no verdict in time, 2: bad input).
EXIT_PREEMPTED = 3


def add_wait_arguments(parser: argparse.ArgumentParser) -> None:
    """--wait, --timeout and --namespace."""
    parser.add_argument("--wait", action="store_true",
                        help="wait for the planner's verdict and print it (JSON); exit 0 on arrived, "
                             f"{EXIT_PREEMPTED} if a newer goal preempted this one, 1 otherwise "
                             "(failed, cancelled, aborted, no verdict in time)")
    parser.add_argument("--timeout", type=positive_float, default=60.0, help="wall seconds (default 60)")
    add_namespace_argument(parser)


def report_verdict(client: Any, goal_id: str | None, timeout: float, prog: str) -> int:
    """Wait for ``goal_id``'s verdict, print it as JSON; 0 on arrival, ``EXIT_PREEMPTED`` when a
    newer goal replaced it, 1 on failure or timeout."""
    verdict = client.verdict(goal_id, timeout) if goal_id else None
    if verdict is None:
        print(f"{prog}: no verdict within {timeout:g} s", file=sys.stderr)
        return 1
    print(json.dumps(verdict))
    state = verdict.get("state")
    if state == "preempted":
        print(f"{prog}: goal {goal_id} was preempted by goal {verdict.get('preempted_by') or '(unknown)'}",
              file=sys.stderr)
        return EXIT_PREEMPTED
    return 0 if state == "arrived" else 1


@contextmanager
def stack_client(node_name: str, timeout: float, prog: str,
                 latched_goals: bool = False, namespace: str = "") -> Iterator[Any | None]:
    """A ``StackClient`` once the planner and simulator answer; None (after one line) if they do not.
    ``latched_goals``: its goals are published transient local (``qos.GOAL_LATCHED``);
    ``namespace``: the stack's (``--namespace``)."""
    ros_env()
    from ..nodes.client import StackClient
    with StackClient(node_name, latched_goals=latched_goals, namespace=namespace) as client:
        if client.wait_ready(min(timeout, 20.0)):
            yield client
        else:
            print(f"{prog}: no planner/simulator found", file=sys.stderr)
            yield None
