"""Start the stack: every node of a launch config as its own process (Ctrl-C stops all).

Without CONFIG the bundled default (the paper's example robot) is used.
"""
from __future__ import annotations

import argparse
import signal

from ..launch import Launcher, load_config


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?", help="launch YAML (default: bundled config/default.yaml)")


def run(args: argparse.Namespace) -> int:
    launcher = Launcher(load_config(args.config))
    signal.signal(signal.SIGINT, launcher.request_stop)
    signal.signal(signal.SIGTERM, launcher.request_stop)
    launcher.start()
    return launcher.run()
