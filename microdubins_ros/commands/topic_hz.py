"""Print the rate messages arrive at on a topic, as ``ros2 topic hz`` does.

Every second (once a new message came) ``average rate: R`` and a tab-indented ``min: ...s
max: ...s std dev: ...s window: N`` line over the last -w N intervals (several topics: one
table row each). Subscribed best effort (ros2's sensor_data preset), so every publisher
matches; the type comes from the graph (waiting up to --wait s). Until Ctrl-C, or --duration S.
"""
from __future__ import annotations

import argparse
import math
import time
from collections import deque
from typing import Any

from .echo import compile_filter, passes, positive_int
from .graph_tools import add_wait_argument
from .tool_args import UsageError, positive_float

DEFAULT_WINDOW = 10000
PRINT_EVERY_S = 1.0

#: (rate [Hz], min, max, std dev of the intervals [s], intervals in the window)
Stat = tuple[float, float, float, float, int]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("topics", nargs="+", metavar="TOPIC", help="topic(s) to measure, e.g. /robots/poses")
    parser.add_argument("-w", "--window", type=positive_int, default=DEFAULT_WINDOW, metavar="N",
                        help=f"intervals averaged over, the latest N (default {DEFAULT_WINDOW})")
    parser.add_argument("--filter", dest="filter_expr", metavar="EXPR",
                        help="count only messages for which this Python expression of m is true")
    parser.add_argument("--wall-time", action="store_true",
                        help="time arrivals by the wall clock (the default, ROS time, is the same "
                             "here: these tools never use sim time)")
    parser.add_argument("--duration", type=positive_float, metavar="S",
                        help="stop after S s (exit 1 if nothing was measured; default: until Ctrl-C)")
    add_wait_argument(parser, 5.0, "each topic's type")


class HzStats:
    """Arrival intervals of one topic (the latest ``window``) and their statistics."""

    def __init__(self, window: int) -> None:
        self.deltas: deque[int] = deque(maxlen=window)
        self.last_ns: int | None = None
        self.reported_ns: int | None = None

    def add(self, t_ns: int) -> None:
        """One arrival at ``t_ns``; a time before the last (a clock reset) starts afresh."""
        if self.last_ns is not None and t_ns < self.last_ns:
            self.deltas.clear()
        elif self.last_ns is not None:
            self.deltas.append(t_ns - self.last_ns)
        self.last_ns = t_ns

    def take(self) -> Stat | None:
        """The statistics if a message came since the last ones taken, else None."""
        if not self.deltas or self.last_ns == self.reported_ns:
            return None
        self.reported_ns = self.last_ns
        n = len(self.deltas)
        mean = sum(self.deltas) / n
        std = math.sqrt(sum((d - mean) ** 2 for d in self.deltas) / n)
        return (1e9 / mean if mean > 0 else 0.0, min(self.deltas) * 1e-9, max(self.deltas) * 1e-9,
                std * 1e-9, n)


def format_stat(stat: Stat) -> str:
    """ros2 topic hz's two lines for one topic."""
    rate, lo, hi, std, n = stat
    return f"average rate: {rate:.3f}\n\tmin: {lo:.3f}s max: {hi:.3f}s std dev: {std:.5f}s window: {n}"


def format_table(rows: list[tuple[str, Stat]]) -> str:
    """ros2 topic hz's table for several topics: centred headers, a ``=`` rule, left-aligned cells."""
    header = ["topic", "rate", "min_delta", "max_delta", "std_dev", "window"]
    cells = [[topic, f"{r:.3f}", f"{lo:.3f}", f"{hi:.3f}", f"{std:.5f}", str(n)]
             for topic, (r, lo, hi, std, n) in rows]
    widths = [max(len(h), *(len(row[i]) for row in cells)) for i, h in enumerate(header)]
    lines = ["   ".join(h.center(w) for h, w in zip(header, widths, strict=True)),
             "=" * (sum(widths) + 3 * (len(header) - 1))]
    lines += ["   ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    code = compile_filter(args.filter_expr)
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import qos_profile_sensor_data

    from .graph_tools import close_node, open_node, resolve
    ctx, node = open_node("microdubins_topic_hz", args)
    executor = SingleThreadedExecutor(context=ctx)
    try:
        names = [resolve(node, t, args) for t in args.topics]
        stats = {name: HzStats(args.window) for name in names}
        for name in names:
            node.create_subscription(_graph_class(node, name, args.wait), name, _counter(node, stats[name], code, args),
                                     qos_profile_sensor_data, raw=code is None)
            if len(names) > 1:
                print(f"Subscribed to [{name}]", flush=True)
        executor.add_node(node)
        return _measure(executor, stats, args.duration)
    finally:
        executor.shutdown(timeout_sec=1.0)
        close_node(ctx, node)


def _graph_class(node: Any, topic: str, wait: float) -> Any:
    """The message class of ``topic``'s one type on the graph (UsageError if none within ``wait``)."""
    from .graph import import_type
    from .graph_tools import wait_for
    types = wait_for(lambda: dict(node.get_topic_names_and_types()).get(topic), wait)
    if not types:
        raise UsageError(f"topic {topic} not found within {wait:g} s")
    if len(types) > 1:
        raise UsageError(f"topic {topic} has more than one type ({', '.join(types)})")
    return import_type(types[0])


def _counter(node: Any, stats: HzStats, code: Any, args: argparse.Namespace) -> Any:
    """The subscription callback: one arrival (if the filter passes)."""
    clock = node.get_clock()

    def on_message(msg: Any) -> None:
        if code is None or passes(code, msg):
            stats.add(time.time_ns() if args.wall_time else clock.now().nanoseconds)
    return on_message


def _measure(executor: Any, stats: dict[str, HzStats], duration: float | None) -> int:
    """Spin, printing every PRINT_EVERY_S s, until ``duration`` (or Ctrl-C); 1 if nothing was measured."""
    start = next_print = time.monotonic()
    measured = False
    while duration is None or time.monotonic() - start < duration:
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() < next_print + PRINT_EVERY_S:
            continue
        next_print = time.monotonic()
        rows = [(topic, stat) for topic, s in stats.items() if (stat := s.take()) is not None]
        if rows:
            measured = True
            print(format_stat(rows[0][1]) if len(stats) == 1 else format_table(rows), flush=True)
    return 0 if measured else 1
