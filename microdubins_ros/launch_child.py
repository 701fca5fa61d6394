"""How the launcher starts a node process: ``python -m microdubins_ros.launch_child MODULE ARGS...``.

Until the node's own handlers are installed (``nodes/runner.py``), SIGINT and SIGTERM end the
process at once and quietly (the launcher may stop a node that is still loading scipy); then
MODULE runs as ``__main__`` with ARGS.  A module that runs to its end without ever importing
rclpy (``module: this``) is not a node: one line and exit status 2, so it is never respawned.
"""
from __future__ import annotations

import os
import runpy
import signal
import sys

#: Exit status of a configuration error (``nodes/runner.CONFIG_ERROR``: never respawned).
CONFIG_ERROR = 2


def _quit(signum: int, frame: object) -> None:
    """Exit now: nothing is open yet.  Not SystemExit: raised while the import machinery runs a
    callback, it is printed as "Exception ignored" and lost, and the node went on starting."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(128 + signum)


def main() -> None:
    signal.signal(signal.SIGINT, _quit)
    signal.signal(signal.SIGTERM, _quit)
    if len(sys.argv) < 2:
        sys.exit("usage: python -m microdubins_ros.launch_child MODULE [ARGS...]")
    module = sys.argv[1]
    sys.argv = [module, *sys.argv[2:]]
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    except ImportError as exc:
        if exc.name and module.startswith(exc.name):
            sys.exit(f"[launch] cannot start {module}: {exc}")
        raise
    if "rclpy" not in sys.modules:
        print(f"[launch] {module} is not a node module: it ran to its end without starting ROS (rclpy)",
              file=sys.stderr, flush=True)
        sys.exit(CONFIG_ERROR)


if __name__ == "__main__":
    main()
