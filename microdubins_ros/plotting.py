"""Pictures of planned schedules in the manner of the paper's Figs. 9 and 10 (matplotlib, Agg)."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from .core.propagation import boundary_states, sample
from .core.schedule import Schedule


def _figure():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, axf) = plt.subplots(2, 1, figsize=(7.5, 9.0), gridspec_kw={"height_ratios": [3.2, 1]})
    return plt, fig, ax, axf


def field_panel(axf, schedule: Schedule) -> None:
    """Step plot of the field direction sign(Bz) over time."""
    events = schedule.field_changes()
    t = [e[0] for e in events]
    s = [e[1] for e in events]
    axf.step(t + [t[-1] * 1.05 + 1e-9], s + [0], where="post", color="k", lw=1.5)
    axf.set_ylim(-1.5, 1.5)
    axf.set_yticks([-1, 0, 1], ["−1 (CW)", "0 (off)", "+1 (CCW)"])
    axf.set_xlabel("time [s]")
    axf.set_ylabel("sign(Bz)")
    axf.grid(alpha=0.3)


def plot_schedule(path: str, states0: np.ndarray, radius: Sequence[float] | np.ndarray,
                  charge_to_mass: Sequence[float] | np.ndarray, schedule: Schedule,
                  field_magnitude: float, goals: np.ndarray | None = None,
                  names: Sequence[str] | None = None, title: str = "") -> str:
    """Draw every robot's trajectory, start, switch points and goal(s), plus the field panel."""
    plt, fig, ax, axf = _figure()
    states0 = np.atleast_2d(np.asarray(states0, dtype=float))
    bz = schedule.signs.astype(float) * field_magnitude
    _, traj = sample(states0, radius, charge_to_mass, schedule.durations, bz, per_segment=200)
    sw = boundary_states(states0, radius, charge_to_mass, schedule.durations, bz)[1:-1]
    names = list(names) if names else [f"robot {j + 1}" for j in range(states0.shape[0])]
    for j in range(states0.shape[0]):
        line, = ax.plot(traj[:, j, 0], traj[:, j, 1], lw=1.8, label=f"{names[j]} path")
        c = line.get_color()
        ax.plot(*states0[j, :2], "o", color=c, ms=8)
        yaw = states0[j, 2] - np.pi / 2
        ax.annotate("", xy=states0[j, :2] + 0.6 * np.array([np.cos(yaw), np.sin(yaw)]),
                    xytext=states0[j, :2], arrowprops=dict(arrowstyle="->", color=c, lw=1.5))
        if sw.size:
            ax.plot(sw[:, j, 0], sw[:, j, 1], "x", color=c, ms=7, mew=2)
    ax.plot([], [], "ko", label="start (arrow: heading)")
    if sw.size:
        ax.plot([], [], "kx", mew=2, label="switch points")
    if goals is not None:
        g = np.atleast_2d(goals)
        ax.plot(g[:, 0], g[:, 1], "r*", ms=16, label="goal / meeting point")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    ax.set_title(title)
    field_panel(axf, schedule)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
