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
    out = Path(args.output)
    if not out.parent.exists():
        raise ValueError(f"output folder '{out.parent}' does not exist")
    plot_bag(args.bag, out, args.title or Path(args.bag).name)
    print(f"wrote {out}")
    return 0


def plot_bag(bag_path: str | Path, out: Path, title: str) -> None:
    """Read the run recorded in ``bag_path`` and draw it to ``out``."""
    from microdubins_ros.bag.reader import BagReader
    from microdubins_ros.bag.trajectory import load_run
    with BagReader(str(bag_path)) as bag:
        data = load_run(bag)
    draw(data, out, title)


def draw(data, out: Path, title: str) -> None:
    """Render :class:`RunData` to a PNG (Agg backend): the x-y plane above, sign(Bz) below."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, axf) = plt.subplots(2, 1, figsize=(8, 9.5),
                                  gridspec_kw={"height_ratios": [3, 1]})
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, (topic, plan) in enumerate(data.plans):
        xs, ys = zip(*plan)
        ax.plot(xs, ys, "--", color="k", lw=0.9, zorder=3,
                label=f"planned ({topic if len(data.plans) == 1 else '/<name>/plan'})" if k == 0 else None)
    for i, path in enumerate(data.paths):
        if not path:
            continue
        c = colors[i % len(colors)]
        xs, ys = zip(*path)
        ax.plot(xs, ys, "-", color=c, lw=1.8, label=f"{data.names[i]} (/robots/poses)")
        ax.plot(xs[0], ys[0], "o", color=c, ms=8, mec="k", label="start" if i == 0 else None)
        if data.switch_points[i]:
            sx, sy = zip(*data.switch_points[i])
            ax.plot(sx, sy, "x", color="k", ms=7, mew=1.5, label="field switch" if i == 0 else None)
        if data.stop_points[i]:
            sx, sy = zip(*data.stop_points[i])
            ax.plot(sx, sy, "s", mfc="none", mec=c, ms=9, mew=1.5, label="field off" if i == 0 else None)
    for j, (label, x, y) in enumerate(data.goals):
        ax.plot(x, y, "*", color="tab:red", ms=14, mec="k", zorder=4,
                label="goal / meeting point" if j == 0 else None)
        ax.annotate(label, (x, y), textcoords="offset points", xytext=(6, 6), fontsize=8)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{title}\ntrajectories ({len(data.paths)} robots, {len(data.switch_times)} switches)",
                 fontsize=11)
    ax.legend(loc="best", fontsize=8)

    if data.field_times:
        end = max(data.end_time, data.field_times[-1])
        t = [min(0.0, data.field_times[0])] + list(data.field_times) + [end]
        s = [0] + list(data.field_signs) + [data.field_signs[-1]]
        axf.step(t, s, where="post", color="tab:purple", lw=1.6, label=f"sign(Bz) ({data.field_source})")
        axf.set_xlim(-0.02 * end, end * 1.02 + 1e-9)
        axf.legend(loc="upper right", fontsize=8)
    else:
        axf.text(0.5, 0.5, "no /field messages", ha="center", va="center", transform=axf.transAxes)
    axf.set_ylim(-1.5, 1.5)
    axf.set_yticks([-1, 0, 1], ["−1 (CW)", "0 (off)", "+1 (CCW)"])
    axf.set_xlabel("time since the first field change [s]")
    axf.set_ylabel("field direction")
    axf.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
