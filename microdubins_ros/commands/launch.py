"""Start the stack: every node of a launch config as its own process (Ctrl-C stops all).

CONFIG is a launch YAML path or the name of a bundled config (``microdubins configs`` lists
them: ``fleet3`` or ``fleet3.yaml``); without CONFIG the bundled default (the paper's example
robot) is used.
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.util
import signal
import sys
from pathlib import Path

from ..launch import Launcher, load_config
from .tool_args import add_namespace_argument

#: What to install when the ROS 2 Python packages are missing (setup.py's ``ros`` extra).
ROS_HINT = "pip install 'microdubins_ros[ros]' (the ROS 2 Jazzy wheels) or source a ROS 2 Jazzy install"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("config", nargs="?",
                        help="launch YAML, or a bundled config's name (default: default.yaml)")
    add_namespace_argument(parser, default=None)
    parser.epilog = ("--namespace NS (or launch.namespace in the config) starts every node in NS with its "
                     "parameter block applied; /clock and /diagnostics are remapped into NS")


def ros_missing() -> str | None:
    """Why rclpy cannot be imported (the nodes need it), or None when it can.  Found, never
    imported: loading rclpy's extension runs rcl's RMW_IMPLEMENTATION check in this process
    (exit 102 for a middleware the launcher itself never uses)."""
    try:
        spec = importlib.util.find_spec("rclpy")
    except (ImportError, ValueError) as exc:
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    if spec is None:
        return "No module named 'rclpy'"
    places = [Path(p) for p in spec.submodule_search_locations or ()]
    if not any(next(place.glob("_rclpy_pybind11*"), None) for place in places):
        return f"rclpy at {places[0] if places else spec.origin} has no compiled extension (_rclpy_pybind11)"
    return None


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if getattr(args, "namespace", None) is not None:
        config = dataclasses.replace(config, namespace=args.namespace)
    missing = ros_missing()
    if missing is not None:     # every node would die with a traceback: one line instead
        print(f"microdubins launch: error: the nodes need ROS 2's rclpy, which cannot be "
              f"imported ({missing}); {ROS_HINT}", file=sys.stderr)
        return 2
    launcher = Launcher(config)
    signal.signal(signal.SIGINT, launcher.request_stop)
    signal.signal(signal.SIGTERM, launcher.request_stop)
    launcher.start()
    return launcher.run()
