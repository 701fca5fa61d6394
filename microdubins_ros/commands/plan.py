"""Plan a minimum-time switching schedule for one robot (paper IV-A).

Example (the paper's): microdubins plan --start 0 0 0 --goal 4 4 --p 3 --json
ALPHA is the paper's angle; the REP 103 yaw is ALPHA - pi/2.  --min-dwell S makes every
field-on segment last at least S seconds (docs/planners.md, "Limits").
"""
from __future__ import annotations

import argparse
from dataclasses import replace

import numpy as np

from ..core.model import RobotParams, RobotState
from ..core.planning import Limits, Options, point_problem, solve
from .common import P_MAX, add_robot_arguments, check_reach, distance, float_range, report, robot_params
from .tool_args import finite_float, seconds


def add_min_dwell(parser: argparse.ArgumentParser) -> None:
    """--min-dwell S: the shortest field-on segment the coils allow [s] (0: no limit)."""
    parser.add_argument("--min-dwell", type=seconds, default=0.0, metavar="S",
                        help="every field-on segment lasts at least S seconds (0, the default: no limit)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """--start, --goal and the shared robot and output arguments."""
    parser.add_argument("--start", nargs=3, type=finite_float, required=True, metavar=("X", "Y", "ALPHA"),
                        help="start position [m] and paper angle alpha [rad]")
    parser.add_argument("--goal", nargs=2, type=finite_float, required=True, metavar=("X", "Y"),
                        help="goal point [m]")
    add_min_dwell(parser)
    add_robot_arguments(parser, "goal")


def run(args: argparse.Namespace) -> int:
    """Check the input (exit 2), plan, print (and draw) the schedule."""
    robot = robot_params(args)
    check_reach("goal is {d} away", distance(args.start, args.goal), args, 1)
    with float_range():
        return _plan(args, robot, RobotState(*args.start))


def _plan(args: argparse.Namespace, robot: RobotParams, start: RobotState) -> int:
    """Plan to the goal; report as text or JSON (exit 0 or 1)."""
    problem = replace(point_problem(start, args.goal, robot, args.field), limits=Limits(min_dwell=args.min_dwell))
    res = solve(problem, args.method, Options(args.p, P_MAX, free_first=args.free_first))

    def draw() -> None:
        from ..plotting import plot_schedule
        plot_schedule(args.plot, start.as_array(), [robot.radius], [robot.charge_to_mass], res.schedule,
                      args.field, goals=np.array([args.goal]),
                      title=f"minimum time T = {res.T:.4g} s, p = {res.p}")
    headline = (f"T = {res.T:.6g} s with p = {res.p} (Dubins bound {res.dubins_bound:.6g} s, "
                f"gap {100 * res.gap:.3g} %)" if res.success else "")
    return report(args, res, draw, headline, "terminal residual")
