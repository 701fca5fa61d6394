"""Ask the planner (service /rendezvous) to make its configured robots meet in minimum time."""
from __future__ import annotations

import argparse
import json
import re
import sys

from ..nodes.tool_args import positive_float, ros_env


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--wait", action="store_true", help="wait for the planner's verdict")
    parser.add_argument("--timeout", type=positive_float, default=60.0, help="wall seconds (default 60)")


def run(args: argparse.Namespace) -> int:
    ros_env()
    from ..nodes.client import StackClient
    with StackClient("microdubins_rendezvous") as client:
        if not client.wait_ready(min(args.timeout, 20.0)):
            print("microdubins rendezvous-request: no planner/simulator found", file=sys.stderr)
            return 1
        resp = client.call("/rendezvous", timeout=min(args.timeout, 10.0))
        if resp is None:
            print("microdubins rendezvous-request: /rendezvous did not answer", file=sys.stderr)
            return 1
        print(resp.message, file=sys.stderr)
        if not resp.success:
            return 1
        if not args.wait:
            return 0
        m = re.search(r"goal_id (\S+)\)", resp.message)
        verdict = client.verdict(m.group(1), args.timeout) if m else None
        if verdict is None:
            print(f"microdubins rendezvous-request: no verdict within {args.timeout:g} s", file=sys.stderr)
            return 1
        print(json.dumps(verdict))
        return 0 if verdict.get("state") == "arrived" else 1
