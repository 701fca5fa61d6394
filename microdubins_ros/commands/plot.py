"""Plot a recorded run: robot trajectories, starts, goals, field switch points, sign(Bz).

Reads /robots/poses (PoseArray, one pose per robot), /field (MagneticField; sign of z, from
header.stamp), goals from /goal_pose (PoseStamped), /clicked_point and /<name>/goal
(PointStamped). Writes a PNG with two panels: the x-y plane (m) and sign(Bz) over time (s).
"""
from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Bag path and output file."""
    parser.add_argument("bag", help="bag folder or .mcap file")
    parser.add_argument("-o", "--output", required=True, metavar="FILE.png",
                        help="image to write")
    parser.add_argument("--title", default=None, help="figure title (default: bag name)")


def run(args: argparse.Namespace) -> int:
    """Load the run and draw it."""
    from microdubins_ros.bag.reader import BagReader
    from microdubins_ros.bag.trajectory import load_run
    out = Path(args.output)
    if not out.parent.exists():
        raise ValueError(f"output folder '{out.parent}' does not exist")
    with BagReader(args.bag) as bag:
        data = load_run(bag)
    draw(data, out, args.title or Path(args.bag).name)
    print(f"wrote {out}")
    return 0


def draw(data, out: Path, title: str) -> None:
    """Render :class:`RunData` to a PNG (Agg backend)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from microdubins_ros.bag.trajectory import position_at

    fig, (ax, axf) = plt.subplots(2, 1, figsize=(8, 9),
                                  gridspec_kw={"height_ratios": [3, 1]})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, path in enumerate(data.paths):
        if not path:
            continue
        c = colors[i % len(colors)]
        xs, ys = zip(*path)
        ax.plot(xs, ys, "-", color=c, lw=1.6, label=f"robot {i}")
        ax.plot(xs[0], ys[0], "o", color=c, ms=8, mec="k",
                label="start" if i == 0 else None)
        for j, t in enumerate(data.switch_times):
            p = position_at(data, i, t)
            if p is not None:
                ax.plot(*p, "x", color="k", ms=7, mew=1.5,
                        label="field switch" if i == 0 and j == 0 else None)
    for j, (label, x, y) in enumerate(data.goals):
        ax.plot(x, y, "*", color="tab:red", ms=14, mec="k",
                label="goal" if j == 0 else None)
        ax.annotate(label, (x, y), textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{title}: trajectories ({len(data.paths)} robots, "
                 f"{len(data.switch_times)} switches)")
    ax.legend(loc="best", fontsize=8)

    if data.field_times:
        end = max(data.times[-1] if data.times else 0.0, data.field_times[-1])
        axf.step(list(data.field_times) + [end], list(data.field_signs) + [data.field_signs[-1]],
                 where="post", color="tab:purple", label="sign(Bz)")
        axf.legend(loc="upper right", fontsize=8)
    else:
        axf.text(0.5, 0.5, "no /field messages", ha="center", va="center",
                 transform=axf.transAxes)
    axf.set_ylim(-1.4, 1.4)
    axf.set_yticks([-1, 0, 1])
    axf.set_xlabel("time [s]")
    axf.set_ylabel("sign(Bz)")
    axf.set_title("field direction")
    axf.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
