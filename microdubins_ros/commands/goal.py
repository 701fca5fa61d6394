"""Send a goal to the planner; with --wait, exit 0 on arrival, 3 if a newer goal preempted it,
and 1 on failure or timeout.

Without --robot the goal goes to /goal_pose (the planner's active robot), with --robot NAME to
/NAME/goal.  --fleet X1 Y1 X2 Y2 ... sends a fleet goal instead: one target per robot (in the
planner's ``fleet_robots`` order, all robots by default) on /robots/goals.
"""
from __future__ import annotations

import argparse
import sys

from .tool_args import finite_float
from .verdict import add_wait_arguments, report_verdict, stack_client


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("x", type=finite_float, nargs="?", help="goal x [m] (map frame)")
    parser.add_argument("y", type=finite_float, nargs="?", help="goal y [m]")
    parser.add_argument("--robot", help="robot name (default: the planner's active robot)")
    parser.add_argument("--fleet", type=finite_float, nargs="+", metavar="X Y",
                        help="a fleet goal: x y [m] of each robot's target, robot after robot")
    add_wait_arguments(parser)


def fleet_targets(values: list[float]) -> list[tuple[float, float]]:
    """Pairs (x, y) from --fleet's flat list; ValueError (exit 2) for an odd count."""
    if len(values) % 2:
        raise ValueError(f"--fleet takes x y pairs, one per robot: got {len(values)} numbers")
    return [(values[k], values[k + 1]) for k in range(0, len(values), 2)]


def run(args: argparse.Namespace) -> int:
    if args.fleet is not None:
        if args.x is not None or args.robot is not None:
            raise ValueError("--fleet replaces X Y and --robot: give one or the other")
        targets = fleet_targets(args.fleet)
    elif args.x is None or args.y is None:
        raise ValueError("the goal X Y is required (or --fleet X1 Y1 X2 Y2 ...)")
    with stack_client("microdubins_goal", args.timeout, "microdubins goal", latched_goals=True,
                      namespace=args.namespace) as client:
        if client is None:
            return 1
        try:
            if args.fleet is not None:
                gid = client.send_fleet_goal(targets)
                what = "fleet goal " + " ".join(f"({x:g}, {y:g})" for x, y in targets)
            else:
                gid = client.send_goal(args.x, args.y, args.robot)
                what = f"goal ({args.x:g}, {args.y:g})"
        except LookupError as exc:
            print(f"microdubins goal: {exc}", file=sys.stderr)
            return 1
        print(f"{what} sent, goal_id {gid}", file=sys.stderr)
        pub = client.fleet_goal_publisher() if args.fleet is not None else client.goal_publisher(args.robot)
        if args.wait:
            status = report_verdict(client, gid, args.timeout, "microdubins goal")
        elif not client.wait_delivered(pub, min(args.timeout, 5.0)):  # before this process exits
            print("microdubins goal: the planner did not acknowledge the goal", file=sys.stderr)
            return 1
        else:
            status = 0
        missed = client.wait_recorded(pub)      # the goal is latched: a running recorder gets it too
        if missed:
            print(f"microdubins goal: warning: recorder {', '.join(sorted(missed))} did not take the goal "
                  f"on {pub.topic_name} (not recorded there?)", file=sys.stderr)
        return status
