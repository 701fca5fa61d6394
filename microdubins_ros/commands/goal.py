"""Send a goal to the planner; with --wait, exit 0 on arrival and 1 on failure or timeout.

Without --robot the goal goes to /goal_pose (the planner's active robot), with --robot NAME to
/NAME/goal.
"""
from __future__ import annotations

import argparse
import sys

from .tool_args import finite_float
from .verdict import add_wait_arguments, report_verdict, stack_client


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("x", type=finite_float, help="goal x [m] (map frame)")
    parser.add_argument("y", type=finite_float, help="goal y [m]")
    parser.add_argument("--robot", help="robot name (default: the planner's active robot)")
    add_wait_arguments(parser)


def run(args: argparse.Namespace) -> int:
    with stack_client("microdubins_goal", args.timeout, "microdubins goal") as client:
        if client is None:
            return 1
        try:
            gid = client.send_goal(args.x, args.y, args.robot)
        except LookupError as exc:
            print(f"microdubins goal: {exc}", file=sys.stderr)
            return 1
        print(f"goal ({args.x:g}, {args.y:g}) sent, goal_id {gid}", file=sys.stderr)
        return report_verdict(client, gid, args.timeout, "microdubins goal") if args.wait else 0
