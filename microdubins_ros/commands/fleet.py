"""Plan every robot of a problem file to its own target under one field, with a certified bound.

Example: microdubins fleet problem.yaml --json --plot fleet.png
The file:
  field_magnitude: 1.0                  # |B| [T]
  robots:                               # alpha (paper angle) or yaw (REP 103); radius [m]; q/m [C/kg]
    - {name: r1, x: 0.0, y: 0.0, alpha: 0.0, radius: 1.0, charge_to_mass: 1.0, target: [2.0, 1.0]}
    - {name: r2, x: 3.0, y: 1.0, yaw: 0.5, radius: 0.5, charge_to_mass: 1.3, target: [4.0, 0.0]}
    - {name: r3, x: 6.0, y: 0.0, alpha: 1.0, radius: 1.0, charge_to_mass: 0.7}   # no target: free
  limits: {min_dwell: 0.0, max_segments: 200, workspace: [-10, -10, 10, 10], min_distance: 0.0}
  obstacles:                            # optional: the arena (docs/planners.md#arenas)
    - polygon: [[1.0, -2.0], [1.5, -2.0], [1.5, 0.5], [1.0, 0.5]]
    - circle: {center: [5.0, 3.0], radius: 0.5}
  map: maze.yaml                        # optional: a Nav2 map_server YAML, relative to this file
All limits are optional: min_dwell [s] per field-on segment, max_segments, workspace
[x_min, y_min, x_max, y_max] [m] for every robot's whole path, min_distance [m] between robots.
A robot's body_radius [m] (default 0: a point) is the disc that keeps clear of the obstacles
and inside the workspace.

The file may hold at most MAX_ROBOTS robots and core.yaml_file.MAX_BYTES bytes (no YAML aliases);
--time-limit covers reading it too: the planner gets what is left.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core.arena import ARENA_KEYS, ArenaError, load_arena
from ..core.blas_threads import single_blas_thread
from ..core.model import alpha_from_yaw
from ..core.node_source import suggest
from ..core.planning import Limits, Problem, solve
from ..core.yaml_file import read_yaml
from .common import dump_json, plot_file
from .tool_args import positive_float

ROBOT_KEYS = {"name", "x", "y", "alpha", "yaw", "radius", "charge_to_mass", "target", "body_radius"}
TOP_KEYS = ("field_magnitude", "robots", "limits", *ARENA_KEYS)
LIMIT_KEYS = ("min_dwell", "max_segments", "workspace", "min_distance")
#: Most robots in a problem: the planner's memory grows with the square of their number.
MAX_ROBOTS = 1000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("problem", help="problem YAML file (see above)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", type=plot_file, metavar="FILE.png", help="draw every robot's path")
    parser.add_argument("--time-limit", type=positive_float, default=10.0, metavar="S",
                        help="seconds for reading the file, the schedule and its certificate (10)")


def _number(where: str, value: Any, positive: bool = False, nonnegative: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or (positive and value <= 0):
        raise ValueError(f"{where} must be a {'positive ' if positive else ''}finite number, got {value!r}")
    if nonnegative and value < 0:
        raise ValueError(f"{where} must be a finite number >= 0, got {value!r}")
    return float(value)


def load_problem(path: str, deadline: float = math.inf) -> tuple[Problem, list[str]]:
    """(problem, robot names) from the file, read by ``deadline`` (``time.monotonic()``);
    ValueError naming the bad field."""
    data = read_yaml(path, "problem file", deadline=deadline)
    if not isinstance(data, dict) or not isinstance(data.get("robots"), list) or not data["robots"]:
        raise ValueError(f"{path}: needs a non-empty 'robots:' list")
    if len(data["robots"]) > MAX_ROBOTS:
        raise ValueError(f"{path}: {len(data['robots'])} robots, at most {MAX_ROBOTS}")
    unknown = sorted(map(str, set(data) - set(TOP_KEYS)))
    if unknown:
        raise ValueError(f"{path}: unknown keys {', '.join(unknown)}{suggest(unknown[0], TOP_KEYS)}")
    limits = load_limits(path, data.get("limits"))
    try:
        arena = load_arena(data, Path(path).parent, deadline=deadline)
    except ArenaError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if not arena.is_empty:
        limits = dataclasses.replace(limits, arena=arena)
    field = _number("field_magnitude", data.get("field_magnitude", 1.0), positive=True)
    rows, names, bodies = [], [], []
    for k, robot in enumerate(data["robots"]):
        where = f"robots[{k}]"
        if not isinstance(robot, dict):
            raise ValueError(f"{where} must be a mapping")
        if set(robot) - ROBOT_KEYS:
            raise ValueError(f"{where}: unknown keys {', '.join(sorted(map(str, set(robot) - ROBOT_KEYS)))}")
        if ("alpha" in robot) == ("yaw" in robot):
            raise ValueError(f"{where}: give exactly one of alpha and yaw")
        target = robot.get("target")
        if target is None:
            target = [math.nan, math.nan]  # a free robot
        elif not (isinstance(target, list) and len(target) == 2):
            raise ValueError(f"{where}.target must be [x, y] (or absent for a free robot)")
        alpha = _number(f"{where}.alpha", robot["alpha"]) if "alpha" in robot \
            else float(alpha_from_yaw(_number(f"{where}.yaw", robot["yaw"])))
        rows.append([_number(f"{where}.x", robot.get("x", 0.0)), _number(f"{where}.y", robot.get("y", 0.0)), alpha,
                     _number(f"{where}.radius", robot.get("radius", 1.0), True),
                     _number(f"{where}.charge_to_mass", robot.get("charge_to_mass", 1.0), True),
                     *(target if robot.get("target") is None else
                       [_number(f"{where}.target[0]", target[0]), _number(f"{where}.target[1]", target[1])])])
        names.append(str(robot.get("name", f"robot{k + 1}")))
        bodies.append(_number(f"{where}.body_radius", robot.get("body_radius", 0.0), nonnegative=True))
    a = np.array(rows)
    if np.all(np.isnan(a[:, 5])):
        raise ValueError(f"{path}: no robot has a target")
    return Problem("fleet", a[:, :3], a[:, 3], a[:, 4], field, a[:, 5:7], limits, np.array(bodies)), names


def load_limits(path: str, block: Any) -> Limits:
    """The ``limits:`` block (absent, or a mapping of ``LIMIT_KEYS``); ValueError naming the field."""
    if block is None:
        return Limits()
    if not isinstance(block, dict):
        raise ValueError(f"{path}: limits must be a mapping of {', '.join(LIMIT_KEYS)}")
    unknown = set(block) - set(LIMIT_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown limits {', '.join(sorted(map(str, unknown)))}")
    values = {k: v for k, v in block.items() if v is not None}
    if isinstance(values.get("workspace"), list):
        values["workspace"] = tuple(values["workspace"])
    return Limits(**values)


def run(args: argparse.Namespace) -> int:
    """Plan, print (and draw); exit 0 when every robot reaches its target, 1 otherwise."""
    deadline = time.monotonic() + args.time_limit
    single_blas_thread()  # small matrices: a BLAS thread pool only contends (core/blas_threads)
    problem, names = load_problem(args.problem, deadline)
    res = solve(problem, time_limit=max(deadline - time.monotonic(), 1e-3))
    if args.plot and res.success:
        from ..plotting import plot_schedule
        plot_schedule(args.plot, problem.starts, problem.radius, problem.charge_to_mass, res.schedule,
                      problem.field_magnitude, goals=problem.goals, names=names,
                      title=f"fleet: T = {res.T:.4g} s, certified bound {res.lower_bound:.4g} s",
                      arena=problem.limits.arena, body_radius=problem.body_radius)
    if args.json:
        out = res.to_dict() | {"names": names}
        if args.plot and res.success:
            out["plot"] = args.plot
        print(dump_json(out))
    elif res.success:
        print(f"T = {res.T:.6g} s, {len(res.schedule)} segments; certified lower bound {res.lower_bound:.6g} s "
              f"(gap {100 * res.gap:.3g} %); largest terminal error {res.residual:.3g} m")
        print(res.message)
    else:
        print(res.message)
    return 0 if res.success else 1
