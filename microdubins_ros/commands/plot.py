"""Plot a recorded run: robot trajectories, starts, goals, field switch points, sign(Bz).

Reads /robots/poses (PoseArray, one pose per robot), /field (MagneticField; sign of z, from
header.stamp), goals from /goal_pose (PoseStamped), /clicked_point and /<name>/goal
(PointStamped). Writes a PNG with two panels: the x-y plane (m) and sign(Bz) over time (s).
"""
from __future__ import annotations

import argparse
from pathlib import Path

from ..plotting import plot_bag


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Bag path and output file."""
    parser.add_argument("bag", help="bag folder or .mcap file")
    parser.add_argument("-o", "--output", required=True, metavar="FILE.png",
                        help="image to write")
    parser.add_argument("--title", default=None, help="figure title (default: bag name)")


def run(args: argparse.Namespace) -> int:
    """Load the run and draw it."""
    out = Path(args.output)
    if not out.parent.exists():
        raise ValueError(f"output folder '{out.parent}' does not exist")
    plot_bag(args.bag, out, args.title or Path(args.bag).name)
    print(f"wrote {out}")
    return 0
