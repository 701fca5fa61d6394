"""Spin an executor on a background thread that outlives a failing callback.

``Executor.spin_once`` raises whatever a callback raised, and rclpy's wait set can raise once when
another thread adds or removes an entity while it waits; a thread that ends on the first such
exception leaves its node deaf for good (a client that never hears a verdict again, a view that
forwards nothing) while the rest of the process runs on.  Here an exception is reported (each
distinct one once, with its traceback) and spinning goes on; only a shutdown ends it.
"""
from __future__ import annotations

import sys
import threading
import traceback
from collections.abc import Callable
from typing import Any, TextIO

from rclpy.executors import ExternalShutdownException, ShutdownException

#: Distinct exceptions reported per thread (a callback failing on every message says so once).
MAX_REPORTED = 10


def spin_while(executor: Any, running: Callable[[], bool], period: float, who: str,
               out: TextIO | None = None) -> None:
    """Spin ``executor`` until ``running()`` is false or its context shuts down; a callback's
    exception is written to ``out`` (stderr) as ``who: …`` and spinning goes on."""
    reported: set[tuple[str, str]] = set()
    while running():
        try:
            executor.spin_once(timeout_sec=period)
        except (ExternalShutdownException, ShutdownException, KeyboardInterrupt):
            return
        except Exception as exc:  # noqa: BLE001 - reported, and the node keeps being spun
            if not running():
                return           # the context was shut down under the spin
            key = (type(exc).__name__, str(exc))
            if key not in reported and len(reported) < MAX_REPORTED:
                reported.add(key)
                print(f"{who}: a callback raised {key[0]}: {key[1]} (spinning on)\n"
                      f"{traceback.format_exc()}", file=out or sys.stderr, flush=True)


def spin_thread(executor: Any, running: Callable[[], bool], period: float, who: str,
                name: str = "executor") -> threading.Thread:
    """``spin_while`` on a started daemon thread."""
    thread = threading.Thread(target=spin_while, args=(executor, running, period, who), name=name, daemon=True)
    thread.start()
    return thread
