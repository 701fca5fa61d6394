"""The ``--executor`` option of the node benchmarks: which executor the node processes spin.

Every node picks its executor from ``$MICRODUBINS_EXECUTOR`` when it starts
(``microdubins_ros/nodes/runner.py``), so setting the variable in the benchmark's own
environment reaches every node process started afterwards.  The benchmark process's own
listeners are not affected (they use their own SingleThreadedExecutor).
"""
from __future__ import annotations

import argparse
import os

from microdubins_ros.nodes.runner import DEFAULT_EXECUTOR, EXECUTOR_ENV

EXECUTORS = ("single", "events")


def add_executor_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--executor", choices=EXECUTORS, default=None,
                        help=f"executor of the node processes (sets ${EXECUTOR_ENV}; default: "
                             f"as inherited, else {DEFAULT_EXECUTOR!r})")


def use_executor(kind: str | None = None) -> str:
    """Node processes started from now on spin ``kind`` (None: leave as is); the executor."""
    if kind:
        os.environ[EXECUTOR_ENV] = kind
    return os.environ.get(EXECUTOR_ENV, DEFAULT_EXECUTOR)
