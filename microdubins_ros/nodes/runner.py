"""The one entry point of every node: init, construct, spin until SIGINT/SIGTERM, clean shutdown.

``run_node(Simulator)`` is each node module's ``main``.  Signals only set a flag that the spin
loop checks between callbacks (rclpy's own handler shuts the context down from another thread,
which can fail a ``take_message`` in progress).  A node started by the launcher also stops
when the launcher dies (even by SIGKILL).  A configuration error raised while the node is
constructed (any ``ValueError``) is one FATAL log line and exit status 2.
"""
from __future__ import annotations

import gc
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Sequence

import rclpy
import rclpy.executors
import rclpy.logging
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

#: Set by the launcher in its children's environment: the launcher's process id.
PARENT_ENV = "MICRODUBINS_PARENT_PID"
#: Executor of the spin loop: "events" (rclpy.experimental.EventsExecutor) or "single".
EXECUTOR_ENV = "MICRODUBINS_EXECUTOR"
DEFAULT_EXECUTOR = "single"


class StopRequest:
    """SIGINT/SIGTERM set ``requested``; the spin loop stops within one period."""

    def __init__(self) -> None:
        self.requested = False
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)

    def __call__(self, signum: int, frame: Any) -> None:
        self.requested = True


def watch_parent(stop: StopRequest, period: float = 0.2) -> None:
    """When started by the launcher, request a stop as soon as the launcher is gone.

    A SIGKILLed launcher cannot forward signals; this keeps its nodes from living on as orphans.
    """
    parent = os.environ.get(PARENT_ENV, "")
    if not parent.isdigit():
        return

    def loop() -> None:
        while os.getppid() == int(parent) and not stop.requested:
            time.sleep(period)
        stop.requested = True

    threading.Thread(target=loop, name="parent-watch", daemon=True).start()


def make_executor(kind: str | None = None) -> rclpy.executors.Executor:
    """The spin loop's executor, chosen by ``kind`` or ``$MICRODUBINS_EXECUTOR``."""
    kind = kind or os.environ.get(EXECUTOR_ENV, DEFAULT_EXECUTOR)
    if kind == "events":
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind == "single":
        return rclpy.executors.SingleThreadedExecutor()
    raise ValueError(f"{EXECUTOR_ENV} must be 'events' or 'single', got {kind!r}")


def _node_name(factory: Callable[..., Node]) -> str:
    """Logger name for a node that failed to construct: its class name, lower case."""
    return getattr(getattr(factory, "func", factory), "__name__", "node").lower()


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             period: float = 0.1) -> int:
    """Run the node ``factory()`` builds until SIGINT/SIGTERM or ROS shutdown; the exit status.

    The node's ``close()`` (if any) runs before it is destroyed, whatever happened.
    """
    rclpy.init(args=list(args) if args is not None else sys.argv,
               signal_handler_options=SignalHandlerOptions.NO)
    stop = StopRequest()
    watch_parent(stop)
    node: Node | None = None
    try:
        try:
            executor = make_executor()
            node = factory()
        except ValueError as exc:  # bad configuration: one line, not a traceback
            rclpy.logging.get_logger(_node_name(factory)).fatal(str(exc))
            return 2
        executor.add_node(node)
        gc.freeze()  # start-up objects out of the cyclic collector: no 25-50 ms gen-2 pauses
        while not stop.requested and rclpy.ok():
            executor.spin_once(timeout_sec=period)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
