"""Argument helpers shared by the planning subcommands."""
from __future__ import annotations

import argparse
import json
import math
from typing import Any, Callable

import numpy as np

from ..core.planning import methods


def add_robot_arguments(parser: argparse.ArgumentParser, kind: str) -> None:
    """--radius, --charge-to-mass, --field, --p, --free-first, --method (the registry's planners of
    ``kind``), --json, --plot."""
    parser.add_argument("--p", default="auto", metavar="P",
                        help="switch budget: at most 2P-1 switches, or 'auto' (default)")
    parser.add_argument("--radius", type=float, default=1.0, metavar="R", help="circle radius R [m] (1)")
    parser.add_argument("--charge-to-mass", type=float, default=1.0, metavar="Q_M",
                        help="charge-to-mass ratio q/m [C/kg] (1)")
    parser.add_argument("--field", type=float, default=1.0, metavar="B",
                        help="field magnitude |B| [T] (1)")
    parser.add_argument("--free-first", action="store_true",
                        help="let the first field direction be -1 too (the paper fixes +1)")
    parser.add_argument("--method", choices=("auto", *methods(kind)), default="auto",
                        help="auto: the first planner that applies (exact when it does); exact: "
                             "closed-form global optimum; sqp: the paper's time-scaled SLSQP from random starts")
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


def report(args: argparse.Namespace, res: Any, draw: Callable[[], None], headline: str,
           residual: str) -> int:
    """Draw (``--plot``), then print ``res`` as JSON or text; exit status 0 on success, else 1.

    ``headline`` is the first text line and ``residual`` names the residual in the last one.
    """
    if args.plot and res.success:
        draw()
    if args.json:
        out = res.to_dict()
        if args.plot and res.success:
            out["plot"] = args.plot
        print(dump_json(out))
    elif res.success:
        print(headline)
        print(f"first direction {res.first_sign:+d}; theta = {np.round(res.theta, 4).tolist()}")
        print(f"switch times [s] = {np.round(res.switch_times, 4).tolist()}")
        print(f"{residual} {res.residual:.3g} m; {res.message}")
    else:
        print(res.message)
    return 0 if res.success else 1
