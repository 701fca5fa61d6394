"""Argument helpers shared by the planning subcommands."""
from __future__ import annotations

import argparse
import json
import math


def add_robot_arguments(parser: argparse.ArgumentParser) -> None:
    """--radius, --charge-to-mass, --field, --p, --free-first, --method, --json, --plot."""
    parser.add_argument("--p", default="auto", metavar="P",
                        help="switch budget: at most 2P-1 switches, or 'auto' (default)")
    parser.add_argument("--radius", type=float, default=1.0, metavar="R", help="circle radius R [m] (1)")
    parser.add_argument("--charge-to-mass", type=float, default=1.0, metavar="Q_M",
                        help="charge-to-mass ratio q/m [C/kg] (1)")
    parser.add_argument("--field", type=float, default=1.0, metavar="B",
                        help="field magnitude |B| [T] (1)")
    parser.add_argument("--free-first", action="store_true",
                        help="let the first field direction be -1 too (the paper fixes +1)")
    parser.add_argument("--method", choices=("exact", "sqp"), default="exact",
                        help="exact: closed-form global optimum; sqp: time-scaled SLSQP, 10 starts")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the trajectories to a PNG")


def dump_json(obj: dict) -> str:
    """JSON with NaN/inf written as null, so any JSON reader accepts it."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v
    return json.dumps(clean(obj))
