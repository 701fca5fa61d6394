"""Plan a minimum-time rendezvous of robots under one field (paper IV-B).

Example (the paper's): microdubins rendezvous --robot 0 0 0 --robot 7 0 1.0471976 --p 3
Each --robot is X Y ALPHA (paper angle); give it two or more times.  --min-dwell S makes every
field-on segment last at least S seconds (docs/planners.md, "Limits").
"""
from __future__ import annotations

import argparse

import numpy as np

from ..core.model import RobotParams, RobotState
from ..core.planning import Limits, Options, Problem, solve
from .common import P_MAX, add_robot_arguments, check_reach, distance, float_range, report, robot_params
from .plan import add_min_dwell
from .tool_args import finite_float

#: Random SLSQP starts of the rendezvous (``core.rendezvous.plan_rendezvous``'s default).
MULTISTARTS = 20


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """--robot (two or more) and the shared robot and output arguments."""
    parser.add_argument("--robot", nargs=3, type=finite_float, action="append", required=True,
                        metavar=("X", "Y", "ALPHA"), help="a robot's start (repeat for each robot)")
    add_min_dwell(parser)
    add_robot_arguments(parser, "rendezvous")


def run(args: argparse.Namespace) -> int:
    """Check the input (exit 2), plan the meeting, print (and draw) the schedule."""
    if len(args.robot) < 2:
        raise ValueError("give --robot at least twice")
    robot = robot_params(args)
    far, i, j = max((distance(a, b), i, j) for i, a in enumerate(args.robot)
                    for j, b in enumerate(args.robot) if i < j)
    check_reach(f"robots {i + 1} and {j + 1} are {{d}} apart", far, args, 2)
    with float_range():
        return _plan(args, robot, [RobotState(*r) for r in args.robot])


def _plan(args: argparse.Namespace, robot: RobotParams, starts: list[RobotState]) -> int:
    """Plan the meeting; report as text or JSON (exit 0 or 1)."""
    problem = Problem.of_robots("rendezvous", starts, [robot] * len(starts), args.field,
                                limits=Limits(min_dwell=args.min_dwell))
    res = solve(problem, args.method, Options(args.p, P_MAX, free_first=args.free_first, starts=MULTISTARTS))

    def draw() -> None:
        from ..plotting import plot_schedule
        plot_schedule(args.plot, np.array([s.as_array() for s in starts]), [robot.radius] * len(starts),
                      [robot.charge_to_mass] * len(starts), res.schedule, args.field,
                      goals=np.array([res.meeting_point]),
                      title=f"rendezvous T = {res.T:.4g} s, p = {res.p}")
    headline = ""
    if res.success:
        assert res.meeting_point is not None  # a solved problem without goals has one (planning.result.finished)
        x, y = res.meeting_point
        headline = f"T = {res.T:.6g} s with p = {res.p}; meeting point ({x:.6g}, {y:.6g}) m"
    return report(args, res, draw, headline, "largest distance at T")
