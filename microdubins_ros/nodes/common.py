"""Helpers shared by the nodes: typed parameter declaration, the robot fleet, node main()."""
from __future__ import annotations

import gc
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import rclpy
import rclpy.executors
import rclpy.signals
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.model import alpha_from_yaw

from ..core.units import NS_PER_S


def declare(node: Node, name: str, default: Any, description: str,
            lo: float | None = None, hi: float | None = None, step: float = 0.0) -> Any:
    """Declare a read-only-by-convention parameter with a typed default and range; return its value."""
    desc = ParameterDescriptor(description=description)
    if lo is not None and hi is not None:
        if isinstance(default, bool):
            pass
        elif isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=int(step))]
        elif isinstance(default, float):
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                            step=float(step))]
    return node.declare_parameter(name, default, desc).value


@dataclass(frozen=True)
class Fleet:
    """The configured robots: names, initial states (N, 3: x, y, α), radii, q/m."""

    names: list[str]
    initial: np.ndarray
    radius: np.ndarray
    charge_to_mass: np.ndarray

    @property
    def n(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of robot ``name``; KeyError with the known names if absent."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"unknown robot {name!r} (known: {', '.join(self.names)})") from None


def _column(name: str, values: Sequence[float], n: int) -> np.ndarray:
    a = np.asarray(list(values), dtype=float)
    if a.size == 1:
        a = np.full(n, a[0])
    if a.size != n:
        raise ValueError(f"parameter {name} has {a.size} entries for {n} robots")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"parameter {name} must be finite")
    return a


def declare_fleet(node: Node) -> Fleet:
    """Declare the parallel robot array parameters shared by simulator and planner."""
    names = declare(node, "robot_names", ["robot1"], "Robot names (topic namespaces), one per robot.")
    n = len(names)
    if n == 0 or len(set(names)) != n or not all(isinstance(s, str) and s.isidentifier() for s in names):
        raise ValueError("robot_names must be unique identifiers, at least one")
    x = _column("robot_x", declare(node, "robot_x", [0.0], "Initial x of each robot [m] (map frame)."), n)
    y = _column("robot_y", declare(node, "robot_y", [0.0], "Initial y of each robot [m]."), n)
    yaw = _column("robot_yaw", declare(node, "robot_yaw", [-0.5 * math.pi],
                                       "Initial REP 103 heading of each robot [rad]; alpha = yaw + pi/2."), n)
    alpha_given = node.declare_parameter(
        "robot_alpha", Parameter.Type.DOUBLE_ARRAY,
        ParameterDescriptor(description="Optional: initial paper angle alpha of each robot [rad]; "
                                        "overrides robot_yaw when set.")).value
    radius = _column("robot_radius", declare(node, "robot_radius", [1.0],
                                             "Turning radius R of each robot [m], > 0 (one value = all)."), n)
    qm = _column("robot_charge_to_mass", declare(node, "robot_charge_to_mass", [1.0],
                                                 "Charge-to-mass ratio q/m of each robot [C/kg], > 0."), n)
    if np.any(radius <= 0) or np.any(qm <= 0):
        raise ValueError("robot_radius and robot_charge_to_mass must be > 0")
    alpha = _column("robot_alpha", alpha_given, n) if alpha_given is not None else alpha_from_yaw(yaw)
    initial = np.stack([x, y, np.asarray(alpha)], axis=-1)
    return Fleet(list(names), initial, radius, qm)


def stamp_ns(stamp: Any) -> int:
    """builtin_interfaces/Time → integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def to_stamp(t_ns: int, msg_stamp: Any) -> Any:
    """Fill a builtin_interfaces/Time from integer nanoseconds (returns it)."""
    msg_stamp.sec, msg_stamp.nanosec = divmod(int(t_ns), NS_PER_S)
    return msg_stamp


PARENT_ENV = "MICRODUBINS_PARENT_PID"


def watch_parent(period: float = 0.5) -> None:
    """If started by the launcher (``MICRODUBINS_PARENT_PID``), SIGINT ourselves when it dies.

    A SIGKILLed launcher cannot forward signals; this keeps its nodes from living on as orphans.
    """
    parent = os.environ.get(PARENT_ENV)
    if not parent or not parent.isdigit():
        return

    def loop() -> None:
        while os.getppid() == int(parent):
            time.sleep(period)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=loop, name="parent-watch", daemon=True).start()


class StopRequest:
    """SIGINT/SIGTERM only set a flag, checked by the spin loop between callbacks.

    rclpy's own handler shuts the context down from another thread, which can fail a
    ``take_message`` in progress (a RuntimeError from the bindings) instead of stopping cleanly.
    """

    def __init__(self) -> None:
        self.requested = False
        signal.signal(signal.SIGINT, self)
        signal.signal(signal.SIGTERM, self)

    def __call__(self, signum: int, frame: Any) -> None:
        self.requested = True


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None,
             period: float = 0.1) -> int:
    """Standard main(): init, spin until SIGINT/SIGTERM (within ``period`` s), clean shutdown."""
    rclpy.init(args=list(args) if args is not None else sys.argv,
               signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    stop = StopRequest()
    watch_parent()
    node = None
    status = 0
    try:
        node = factory()
        executor = rclpy.executors.SingleThreadedExecutor()
        executor.add_node(node)
        gc.freeze()  # start-up objects (rclpy, numpy, scipy) out of the collector: no 50 ms gen-2 pauses
        while not stop.requested and rclpy.ok():
            executor.spin_once(timeout_sec=period)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ValueError as exc:  # bad configuration: one line, not a traceback
        (node.get_logger() if node else rclpy.logging.get_logger("microdubins")).fatal(str(exc))
        status = 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return status
