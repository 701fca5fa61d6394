"""The paper's example end to end: launch the stack, record it, send the goal, print T and the error.

Uses the bundled config (start (0, 0), α = 0, R = 1 m, q/m = 1 C/kg, |B| = 1 T, p = 3, goal
(4, 4)) unless --config names another; the config's ``launch.demo`` block sets the goal, the
robot and the timeout, or a fleet goal (``fleet: [[x, y], ...]``, one target per robot the
planner's ``fleet_robots`` addresses), which sends every robot to its own target and prints
every robot's final error (e.g. --config config/fleet3.yaml).  The recorder node records
every topic of the run to a bag folder (``OUTPUT_DIR/demo_<date-time>/``) and the plot of that
bag is written beside it (``….png``).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..core.names import resolve
from ..core.units import to_ns
from ..launch import LaunchConfig, Launcher, NodeSpec, load_config
from .tool_args import add_namespace_argument, positive_float, ros_env
from .view import DEFAULT_PORT as VIEW_PORT
from .view import port_number


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="launch YAML (default: the bundled config/default.yaml)")
    parser.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    parser.add_argument("--timeout", type=positive_float, help="wall seconds (default: launch.demo.timeout)")
    parser.add_argument("--quiet", action="store_true", help="do not show the nodes' log lines")
    parser.add_argument("--output-dir", default="out", metavar="DIR",
                        help="where the bag folder and its plot go (default: ./out)")
    parser.add_argument("--no-record", action="store_true",
                        help="run without the recorder (no bag, no plot)")
    parser.add_argument("--view", action="store_true",
                        help="after the goal keep the stack up with the view server on (microdubins view: "
                             "open the printed URL in Foxglove or Lichtblick); Ctrl-C stops")
    parser.add_argument("--view-port", type=port_number, default=VIEW_PORT, metavar="PORT",
                        help=f"the view server's port (default {VIEW_PORT}; 127.0.0.1 only)")
    add_namespace_argument(parser, default=None)   # unset: the config's launch.namespace


RECORDER = "recorder"
RECORDER_MODULE = "microdubins_ros.nodes.recorder"
#: The recorder's ``~/status``: latched, one value per recorded topic ("N written, ...").
RECORDER_STATUS = f"/{RECORDER}/status"
#: How often the demo's recorder reports (unless the config says): the wait below reads it.
STATUS_PERIOD = 0.1
#: Topics the recorder must be subscribed to before the goal is sent (the rest is picked up too).
MUST_RECORD = ("/robots/poses", "/field", "/field/applied", "/diagnostics", "/plan", "/clock")
#: Of those, the ones published all the time, by the simulator (/clock, /robots/poses) and the
#: planner (/diagnostics): messages written on them show both processes deliver to the recorder.
FLOWING = ("/clock", "/robots/poses", "/diagnostics")


def new_bag_path(output_dir: Path, now: time.struct_time | None = None) -> Path:
    """``output_dir/demo_YYYY_MM_DD-HH_MM_SS`` (rosbag2's naming), with ``_N`` if it exists."""
    base = output_dir / time.strftime("demo_%Y_%m_%d-%H_%M_%S", now or time.localtime())
    path, n = base, 1
    while path.exists() or path.with_suffix(".png").exists():
        path, n = base.with_name(f"{base.name}_{n}"), n + 1
    return path


def with_recorder(config: LaunchConfig, bag: Path) -> LaunchConfig:
    """``config`` with the recorder node enabled, recording every topic into ``bag``."""
    nodes = [n for n in config.nodes if n.name != RECORDER]
    old = next((n for n in config.nodes if n.name == RECORDER), None)
    nodes.append(replace(old, enabled=True) if old else NodeSpec(RECORDER, RECORDER_MODULE))
    params = dict(config.params)
    block: dict[str, Any] = {"status_period": STATUS_PERIOD}
    block |= (params.get(RECORDER) or {}).get("ros__parameters", {}) or {}
    block |= {"output": str(bag), "all": True}
    params[RECORDER] = {"ros__parameters": block}
    return replace(config, nodes=tuple(nodes), params=params)


def recorded_counts(status: Any) -> dict[str, int]:
    """Messages written per topic, from one recorder status (a DiagnosticArray)."""
    values = status.status[0].values if status.status else []
    return {kv.key: int(kv.value.split(" ", 1)[0]) for kv in values
            if kv.key.startswith("/") and " written" in kv.value}


def wait_recording(client: Any, robot: str | None, timeout: float, goal_pub: Any = None) -> None:
    """Block until the recorder records the run: its status lists the stack's topics and the
    goal topic, it has written messages from the simulator and the planner (``FLOWING``), and
    the goal publisher matches it (besides the planner): ``goal_pub``, or the goal publisher of
    ``robot`` (``/goal_pose`` when None).

    The recorder subscribes only to topics whose publishers it has discovered, so its side of
    each match is made as it subscribes; messages written from a process show that the
    process has discovered the recorder's subscriptions, which the recorder announced together.
    """
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    goal_pub = client.goal_publisher(robot) if goal_pub is None else goal_pub
    topics = [*(resolve(t, client.namespace) for t in MUST_RECORD), goal_pub.topic_name]
    flowing = [resolve(t, client.namespace) for t in FLOWING]
    counts: dict[str, int] = {}
    client.node.create_subscription(   # kept: destroying it under the spinning client is unsafe
        DiagnosticArray, resolve(RECORDER_STATUS, client.namespace), lambda msg: counts.update(recorded_counts(msg)),
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def recording() -> bool:
        return (all(t in counts for t in topics) and all(counts[t] > 0 for t in flowing)
                and goal_pub.get_subscription_count() >= 2)
    deadline = time.monotonic() + timeout
    while not recording():
        if time.monotonic() > deadline:
            raise RuntimeError(f"the recorder did not record {', '.join(topics)} within {timeout:g} s")
        time.sleep(0.02)


def _point(value: Any) -> bool:
    """True for [x, y] (two numbers)."""
    return isinstance(value, list) and len(value) == 2 and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)


def demo_settings(config: LaunchConfig) -> tuple[tuple[float, float], str | None, float]:
    """(goal, robot, timeout) from the config's ``launch.demo`` block."""
    demo = config.extra.get("demo", {}) or {}
    goal = demo.get("goal", [4.0, 4.0])
    if not _point(goal):
        raise ValueError("launch.demo.goal must be [x, y]")
    return (float(goal[0]), float(goal[1])), demo.get("robot"), float(demo.get("timeout", 60.0))


def fleet_settings(config: LaunchConfig) -> list[tuple[float, float]] | None:
    """The fleet goal of the ``launch.demo`` block (``fleet: [[x, y], ...]``), or None."""
    targets = (config.extra.get("demo", {}) or {}).get("fleet")
    if targets is None:
        return None
    if not (isinstance(targets, list) and targets and all(_point(t) for t in targets)):
        raise ValueError("launch.demo.fleet must be [[x, y], ...], one target per robot")
    return [(float(x), float(y)) for x, y in targets]


def goal_demo(client: Any, config: LaunchConfig, deadline: float) -> dict[str, Any]:
    """Send the demo goal to the running stack, wait for the verdict; the summary dict."""
    goal, robot, _ = demo_settings(config)
    summary: dict[str, Any] = {"goal": list(goal), "robot": robot, "config": config.source}
    gid = client.send_goal(goal[0], goal[1], robot if robot else None)
    verdict = _verdict(client, gid, deadline)
    poses = _poses_at_end(client, verdict)
    names_robot = verdict.get("robot", "")
    names = config.node_params("simulator").get("robot_names", ["robot1"])
    k = names.index(names_robot) if names_robot in names else 0
    err = float("nan")
    if poses is not None:
        import numpy as np
        err = float(np.hypot(*(poses.xy[k] - np.asarray(goal))))
        summary["final_position"] = [float(v) for v in poses.xy[k]]
    return summary | {"state": verdict.get("state"), "robot": names_robot,
                      "T": float(verdict.get("T", "nan")), "final_error": err,
                      "dubins_bound": float(verdict.get("dubins_bound", "nan")),
                      "gap": float(verdict.get("gap", "nan")), "p": int(float(verdict.get("p", "0"))),
                      "planner_final_error": float(verdict.get("final_error", "nan")),
                      "arrival_time": float(verdict.get("arrival_time", "nan")),
                      "reason": verdict.get("reason", "")}


def fleet_demo(client: Any, config: LaunchConfig, deadline: float) -> dict[str, Any]:
    """Send the demo's fleet goal to the running stack, wait for the verdict; the summary dict
    with every addressed robot's final position and error [m] (measured from /robots/poses)."""
    import numpy as np
    targets = fleet_settings(config)
    if targets is None:
        raise ValueError("a fleet demo needs launch.demo.fleet: [[x, y], ...]")
    gid = client.send_fleet_goal(targets)
    verdict = _verdict(client, gid, deadline)
    poses = _poses_at_end(client, verdict)
    names = config.node_params("simulator").get("robot_names", ["robot1"])
    robots = [r for r in verdict.get("robot", "").split(",") if r]
    summary: dict[str, Any] = {"kind": "fleet", "config": config.source, "goal_id": gid, "robots": robots,
                               "targets": [list(t) for t in targets]}
    if poses is not None and len(robots) == len(targets) and all(r in names for r in robots):
        xy = poses.xy[[names.index(r) for r in robots]]
        summary["final_positions"] = xy.tolist()
        summary["final_errors"] = np.hypot(*(xy - np.asarray(targets)).T).tolist()
    errors = summary.get("final_errors", [float("nan")])
    return summary | {"state": verdict.get("state"), "T": float(verdict.get("T", "nan")),
                      "final_error": float(max(errors)),
                      "lower_bound": float(verdict.get("lower_bound", "nan")),
                      "gap": float(verdict.get("gap", "nan")),
                      "switches": int(verdict.get("switches", "0")),
                      "planner_final_error": float(verdict.get("final_error", "nan")),
                      "arrival_time": float(verdict.get("arrival_time", "nan")),
                      "reason": verdict.get("reason", "")}


def _verdict(client: Any, goal_id: str, deadline: float) -> dict[str, str]:
    """The planner's verdict on ``goal_id`` by the ``deadline`` (monotonic s); RuntimeError if none."""
    verdict = client.verdict(goal_id, max(1.0, deadline - time.monotonic()))
    if verdict is None:
        raise RuntimeError("no verdict within the demo's timeout")
    return verdict


def _poses_at_end(client: Any, verdict: dict[str, str]) -> Any:
    """The robots' poses once the simulator is past the plan's end (``t_end`` of the verdict)."""
    t_end = to_ns(float(verdict.get("t_end", "0")))
    client.wait_for(lambda: client.poses is not None and client.poses.stamp_ns >= t_end, 5.0)
    return client.poses


def run_demo(config: LaunchConfig, timeout: float | None = None, log: Any = None,
             on_ready: Callable[[Any, Launcher], None] | None = None,
             hold: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """Launch ``config``, send its demo goal, wait for the verdict; the summary dict.

    ``on_ready(client, launcher)`` runs once the stack answers, before the goal is sent (a hook
    for extensions such as recording); ``hold(summary)`` after the verdict, while the stack is
    still up (``--view`` waits there).  Everything started here is stopped before returning.
    """
    ros_env()
    from ..nodes.client import StackClient
    _, _, default_timeout = demo_settings(config)
    fleet = fleet_settings(config) is not None
    timeout = timeout or default_timeout
    launcher = Launcher(config, out=log if log is not None else sys.stderr)
    wall0 = time.monotonic()
    launcher.start()
    supervisor = threading.Thread(target=launcher.run, daemon=True)
    supervisor.start()
    client = StackClient("microdubins_demo", namespace=config.namespace)
    try:
        if not client.wait_ready(timeout):
            raise RuntimeError("the stack did not come up (no poses or no planner)")
        if on_ready is not None:
            on_ready(client, launcher)
        summary = (fleet_demo if fleet else goal_demo)(client, config, wall0 + timeout)
        summary = summary | {"wall_time": time.monotonic() - wall0}
        if hold is not None:
            hold(summary)
        return summary
    finally:
        client.close()
        launcher.request_stop()
        supervisor.join(timeout=config.stop_timeout + 2.0)


def run_recorded_demo(config: LaunchConfig, output_dir: Path, timeout: float | None = None,
                      log: Any = None, hold: Callable[[dict[str, Any]], None] | None = None) -> dict[str, Any]:
    """:func:`run_demo` with the recorder on; adds ``bag`` and ``plot`` to the summary."""
    from ..plotting import plot_bag
    bag = new_bag_path(output_dir)
    config = with_recorder(config, bag)
    _, robot, default_timeout = demo_settings(config)
    fleet = fleet_settings(config) is not None

    def record(client: Any, _: Launcher) -> None:
        wait_recording(client, robot, timeout or default_timeout,
                       client.fleet_goal_publisher() if fleet else None)
    summary = run_demo(config, timeout, log, on_ready=record, hold=hold)
    if not (bag / "metadata.yaml").is_file():
        raise RuntimeError(f"the recorder left no finished bag in {bag}")
    plot = bag.with_suffix(".png")
    plot_bag(bag, plot, f"microdubins demo: {_goal_text(summary)}")
    return summary | {"bag": str(bag), "plot": str(plot)}


def _goal_text(summary: dict[str, Any]) -> str:
    """"goal (x, y)" or "fleet goal (x1, y1) (x2, y2) ..." of a summary."""
    if summary.get("kind") == "fleet":
        return "fleet goal " + " ".join(f"({x:g}, {y:g})" for x, y in summary["targets"])
    return f"goal ({summary['goal'][0]:g}, {summary['goal'][1]:g})"


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """The demo's printed summary: the verdict, T with its bound and gap, and the final error(s)."""
    if summary.get("kind") != "fleet":
        lines = [f"state {summary['state']}: T = {summary['T']:.6f} s (Dubins bound "
                 f"{summary['dubins_bound']:.6f} s, gap {100 * summary['gap']:.2f} %, p = {summary['p']}), "
                 f"final error {summary['final_error']:.3e} m at goal ({summary['goal'][0]:g}, {summary['goal'][1]:g})"]
    else:
        bound = (f"certified bound {summary['lower_bound']:.6f} s, gap {100 * summary['gap']:.2f} %"
                 if math.isfinite(summary["lower_bound"]) else "no bound certified within the time limit")
        lines = [f"state {summary['state']}: T = {summary['T']:.6f} s ({bound}), {summary['switches']} switches"]
        errors = summary.get("final_errors", [math.nan] * len(summary["targets"]))
        names = summary["robots"] if len(summary["robots"]) == len(errors) else ["?"] * len(errors)
        lines += [f"{name}: final error {err:.3e} m at target ({x:g}, {y:g})"
                  for name, err, (x, y) in zip(names, errors, summary["targets"], strict=True)]
    if summary.get("reason"):
        lines.append(f"reason: {summary['reason']}")
    if "bag" in summary:
        lines += [f"bag:  {summary['bag']}", f"plot: {summary['plot']}"]
    return lines


def prepare_output_dir(path: Path) -> Path:
    """Create ``path`` if needed; ValueError (exit 2, one line) when it cannot hold a bag."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"cannot create output folder '{path}': {exc.strerror}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise ValueError(f"output folder '{path}' is not writable")
    return path


def run(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    if getattr(args, "namespace", None) is not None:
        config = replace(config, namespace=args.namespace)
    output_dir = None if args.no_record else prepare_output_dir(Path(args.output_dir))
    import io
    log = io.StringIO() if args.quiet else sys.stderr
    view: Any = None   # a ViewServer once started (view.start imports foxglove lazily, returns Any)
    shown = False

    def hold(summary: dict[str, Any]) -> None:   # --view: the verdict, the URL, then until Ctrl-C
        nonlocal shown
        from .view import url, wait_for_interrupt
        if not args.json:
            print("\n".join(summary_lines(summary)), flush=True)
            shown = True
        print(f"view: {url('127.0.0.1', view.port)} (Foxglove or Lichtblick: Open connection → Foxglove "
              "WebSocket); the stack stays up, Ctrl-C stops it", file=sys.stderr if args.json else sys.stdout,
              flush=True)
        wait_for_interrupt()
    try:
        if args.view:   # before the stack: a busy port fails first; topics are picked up as they appear
            from .view import start
            view = start("127.0.0.1", args.view_port, namespace=config.namespace)
        if output_dir is None:
            summary = run_demo(config, args.timeout, log, hold=hold if view else None)
        else:
            summary = run_recorded_demo(config, output_dir, args.timeout, log, hold=hold if view else None)
    except (RuntimeError, OSError, LookupError) as exc:
        print(f"microdubins demo: {exc}", file=sys.stderr)
        return 1
    finally:
        if view is not None:
            view.close()
    if args.json:
        print(json.dumps(summary))
    else:   # with --view the verdict is out already: only the bag and plot lines are new
        print("\n".join(line for line in summary_lines(summary)
                        if not shown or line.startswith(("bag:", "plot:"))))
    return 0 if summary["state"] == "arrived" else 1
