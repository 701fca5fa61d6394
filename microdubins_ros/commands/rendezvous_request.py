"""Ask the planner (service /rendezvous) to make its configured robots meet in minimum time."""
from __future__ import annotations

import argparse
import re
import sys

from .verdict import add_wait_arguments, report_verdict, stack_client


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_wait_arguments(parser)


def run(args: argparse.Namespace) -> int:
    with stack_client("microdubins_rendezvous", args.timeout, "microdubins rendezvous-request",
                      namespace=args.namespace) as client:
        if client is None:
            return 1
        resp = client.call("/rendezvous", timeout=min(args.timeout, 10.0))
        if resp is None:
            print(f"microdubins rendezvous-request: {client.namespace}/rendezvous did not answer", file=sys.stderr)
            return 1
        print(resp.message, file=sys.stderr)
        if not resp.success:
            return 1
        if not args.wait:
            return 0
        m = re.search(r"goal_id (\S+)\)", resp.message)
        return report_verdict(client, m.group(1) if m else None, args.timeout,
                              "microdubins rendezvous-request")
