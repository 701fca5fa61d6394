"""Plot a recorded run: robot trajectories, starts, goals, field switch points, sign(Bz).

Reads /robots/poses (PoseArray, one pose per robot), /field (MagneticField; sign of z, from
header.stamp), goals from /goal_pose (PoseStamped), /clicked_point and /<name>/goal
(PointStamped). Writes a PNG with two panels: the x-y plane (m) and sign(Bz) over time (s).
The arena is drawn under the paths: --arena FILE (its exact polygons, circles and map), else the
bag's /map (the planner's occupancy grid), if it has one; --body-radius draws each robot's body
disc at its first and last pose.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..core.arena import ArenaError, read_arena
from ..plotting import plot_bag
from .tool_args import UsageError


def arena_file(text: str) -> object:
    """argparse type of --arena: the arena read now (a bad file: one line, exit 2)."""
    try:
        return read_arena(text)
    except ArenaError as exc:
        raise UsageError(str(exc)) from None


def body_radii(text: str) -> list[float]:
    """argparse type of --body-radius: one radius for all, or one per robot, comma-separated [m] > 0."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise UsageError(f"not a number list: {text!r}") from None
    if not values or not all(v > 0 and v < float("inf") for v in values):
        raise UsageError(f"must be radii > 0 [m]: {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Bag path and output file."""
    parser.add_argument("bag", help="bag folder or .mcap file")
    parser.add_argument("-o", "--output", required=True, metavar="FILE.png",
                        help="image to write")
    parser.add_argument("--title", default=None, help="figure title (default: bag name)")
    parser.add_argument("--arena", type=arena_file, default=None, metavar="FILE",
                        help="arena YAML (obstacles, map) drawn under the paths; default: the bag's /map")
    parser.add_argument("--body-radius", type=body_radii, default=None, metavar="R[,R...]",
                        help="each robot's body radius [m] (one for all, or one per robot), drawn at its "
                             "first and last pose")


def run(args: argparse.Namespace) -> int:
    """Load the run and draw it."""
    out = Path(args.output)
    if not out.parent.exists():
        raise ValueError(f"output folder '{out.parent}' does not exist")
    plot_bag(args.bag, out, args.title or Path(args.bag).name, args.arena, args.body_radius)
    print(f"wrote {out}")
    return 0
