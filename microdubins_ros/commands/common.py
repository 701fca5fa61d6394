"""Argument helpers shared by the planning subcommands."""
from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from ..core.model import RobotParams
from ..core.planning import methods
from ..core.planning.point_exact import FAR_RADII
from ..core.planning.problem import check_p
from ..plotting import check_output_file
from .tool_args import UsageError, positive_float

#: The largest p that ``--p auto`` tries (passed to the planners as ``p_max``).
P_MAX = 12

EXIT_STATUS = f"""exit status: 0 planned; 1 no schedule found (the reason on stdout, or as "message" in
the JSON), e.g. a target out of reach of the budget p (the message names the smallest p that
reaches it; p = auto tries up to p_max = {P_MAX}); 2 bad input (one line on stderr), including a
target so far that no switch budget reaches it (more than {FAR_RADII:.0e} R: 2p arcs of radius R
move a robot at most 4pR)."""


def switch_budget(text: str) -> int | str:
    """argparse type of --p: a whole number >= 1, or 'auto'."""
    try:
        return check_p(text)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def plot_file(text: str) -> str:
    """argparse type of --plot: a file that can be written (so it is checked before planning)."""
    try:
        check_output_file(text)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return text


def add_robot_arguments(parser: argparse.ArgumentParser, kind: str) -> None:
    """--radius, --charge-to-mass, --field, --p, --free-first, --method (the registry's planners of
    ``kind``), --json, --plot; the exit statuses as the help's epilog."""
    parser.epilog = EXIT_STATUS
    parser.add_argument("--p", type=switch_budget, default="auto", metavar="P",
                        help="switch budget: at most 2P-1 switches, or 'auto' (default)")
    parser.add_argument("--radius", type=positive_float, default=1.0, metavar="R",
                        help="circle radius R [m] (1)")
    parser.add_argument("--charge-to-mass", type=positive_float, default=1.0, metavar="Q_M",
                        help="charge-to-mass ratio q/m [C/kg] (1)")
    parser.add_argument("--field", type=positive_float, default=1.0, metavar="B",
                        help="field magnitude |B| [T] (1)")
    parser.add_argument("--free-first", action="store_true",
                        help="let the first field direction be -1 too (the paper fixes +1)")
    parser.add_argument("--method", choices=("auto", *methods(kind)), default="auto",
                        help="auto: the first planner that applies (exact when it does); exact: "
                             "closed-form global optimum; sqp: the paper's time-scaled SLSQP from random starts")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot", type=plot_file, metavar="FILE.png", help="draw the trajectories to a PNG")


def robot_params(args: argparse.Namespace) -> RobotParams:
    """The robot of --radius and --charge-to-mass, once its turn rate (q/m)|B| is a usable float."""
    omega = args.charge_to_mass * args.field
    if not 0 < omega < math.inf:
        raise ValueError(f"turn rate (q/m)|B| = {args.charge_to_mass:g} * {args.field:g} rad/s "
                         "is out of floating-point range")
    return RobotParams(args.radius, args.charge_to_mass)


def distance(a: Sequence[float], b: Sequence[float]) -> float:
    """|b - a| of two (x, y, ...) points [m], without overflow (inf only beyond the largest float)."""
    return 2.0 * math.hypot(b[0] / 2 - a[0] / 2, b[1] / 2 - a[1] / 2)


def check_reach(what: str, d: float, args: argparse.Namespace, movers: int) -> None:
    """ValueError (exit 2) if a gap of ``d`` m, closed by ``movers`` robots, is beyond any sane
    budget (more than ``FAR_RADII`` radii: 2p arcs of radius R move a robot at most 4pR, so p would
    exceed 2.5e8).  Nearer targets go to the planner, which names the smallest p that reaches
    them (exit 1).  ``what`` has a ``{d}`` field."""
    if d > movers * FAR_RADII * args.radius:
        length = f"{d:.3g} m" if math.isfinite(d) else f"more than {np.finfo(float).max:.3g} m"
        each = "a robot" if movers == 1 else "each robot"
        raise ValueError(f"{what.format(d=length)}: beyond reach for any switch budget (2p arcs of "
                         f"R = {args.radius:g} m move {each} at most 4pR)")


@contextmanager
def float_range() -> Iterator[None]:
    """Planning where a number overflows: one ValueError (exit 2), not RuntimeWarnings and inf."""
    try:
        with np.errstate(over="raise"):
            yield
    except (FloatingPointError, OverflowError) as exc:
        raise ValueError(f"numbers out of floating-point range while planning ({exc}): "
                         "use coordinates nearer 0 or a larger --radius") from None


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
