"""Plan a minimum-time rendezvous of robots under one field (paper IV-B).

Example (the paper's): microdubins rendezvous --robot 0 0 0 --robot 7 0 1.0471976 --p 3
Each --robot is X Y ALPHA (paper angle); give it two or more times.
"""
from __future__ import annotations

import argparse

import numpy as np

from ..core.model import RobotParams, RobotState
from ..core.rendezvous import plan_rendezvous
from .common import add_robot_arguments, report


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", nargs=3, type=float, action="append", required=True,
                        metavar=("X", "Y", "ALPHA"), help="a robot's start (repeat for each robot)")
    add_robot_arguments(parser, "rendezvous")


def run(args: argparse.Namespace) -> int:
    if len(args.robot) < 2:
        raise ValueError("give --robot at least twice")
    starts = [RobotState(*r) for r in args.robot]
    robot = RobotParams(args.radius, args.charge_to_mass)
    res = plan_rendezvous(starts, robot, args.p, field_magnitude=args.field,
                          free_first=args.free_first, method=args.method)

    def draw() -> None:
        from ..plotting import plot_schedule
        plot_schedule(args.plot, np.array([s.as_array() for s in starts]), [robot.radius] * len(starts),
                      [robot.charge_to_mass] * len(starts), res.schedule, args.field,
                      goals=np.array([res.meeting_point]),
                      title=f"rendezvous T = {res.T:.4g} s, p = {res.p}")
    headline = (f"T = {res.T:.6g} s with p = {res.p}; meeting point "
                f"({res.meeting_point[0]:.6g}, {res.meeting_point[1]:.6g}) m" if res.success else "")
    return report(args, res, draw, headline, "largest distance at T")
