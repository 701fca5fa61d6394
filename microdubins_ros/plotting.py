"""Every picture of the package (matplotlib, Agg): planned schedules in the manner of the paper's
Figs. 9 and 10 (``plot_schedule``, for ``plan``/``rendezvous --plot``) and recorded runs
(``plot_bag``, for ``microdubins plot`` and the demo).  Both have the x-y plane above and the
field direction sign(Bz) over time below (``field_axes``).  An arena is drawn under the paths
(``draw_arena``: polygons and circles filled, the map's occupied cells as an image over their
exact extent) and each robot's body disc where a body radius is given (``draw_bodies``)."""
from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .core.arena import Arena
from .core.propagation import boundary_states, sample
from .core.schedule import Schedule


def _figure(size: tuple[float, float], ratios: tuple[float, float]) -> tuple[Any, Any, Any, Any]:
    """(pyplot, figure, x-y axes, field axes) on the Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (ax, axf) = plt.subplots(2, 1, figsize=size, gridspec_kw={"height_ratios": list(ratios)})
    return plt, fig, ax, axf


def field_axes(axf: Any, xlabel: str, ylabel: str) -> None:
    """The field panel's frame: sign(Bz) ∈ {−1, 0, +1} labelled CW / off / CCW."""
    axf.set_ylim(-1.5, 1.5)
    axf.set_yticks([-1, 0, 1], ["−1 (CW)", "0 (off)", "+1 (CCW)"])
    axf.set_xlabel(xlabel)
    axf.set_ylabel(ylabel)
    axf.grid(True, alpha=0.3)


def xy_axes(ax: Any, title: str, fontsize: int) -> None:
    """The x-y panel's frame: metres, equal aspect, legend."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=fontsize)
    ax.set_title(title, fontsize=11)


#: The obstacles' colour (muted, opaque: a path over an obstacle stands out) and their z-order
#: (above the grid lines, below the paths).
ARENA_COLOUR = (0.45, 0.47, 0.52)
ARENA_EDGE = (0.22, 0.24, 0.28)
ARENA_ZORDER = 1.6


def draw_arena(ax: Any, arena: Arena | None, label: str = "obstacles") -> None:
    """The arena under the paths: every polygon and circle filled and outlined, the map's occupied
    cells as one image (origin lower, extent the map's, nearest pixels: each cell exactly where
    it is); ``label`` once in the legend."""
    if arena is None or arena.is_empty:
        return
    from matplotlib.patches import Circle, Polygon
    style = dict(facecolor=ARENA_COLOUR, edgecolor=ARENA_EDGE, lw=0.8, zorder=ARENA_ZORDER)
    patches = [Polygon(p.vertices, closed=True, **style) for p in arena.polygons] + \
        [Circle(c.center, c.radius, **style) for c in arena.circles]
    for patch in patches:
        ax.add_patch(patch)
    grid = arena.grid
    if grid is not None and grid.occupied.any():
        rgba = np.zeros((*grid.shape, 4))
        rgba[grid.occupied] = (*ARENA_COLOUR, 1.0)
        x0, y0, x1, y1 = grid.extent()
        ax.imshow(rgba, origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest", zorder=ARENA_ZORDER,
                  aspect="auto")
    lo = arena.bounds()
    if lo is not None:   # patches do not move the data limits by themselves
        ax.update_datalim([(lo[0], lo[1]), (lo[2], lo[3])])
        ax.autoscale_view()
    ax.fill([], [], color=ARENA_COLOUR, label=label)


def draw_bodies(ax: Any, xy: Any, radius: Any, colours: Sequence[Any], label: str | None = "body") -> None:
    """A body disc (outlined, lightly filled) of radius ``radius[j]`` [m] at each ``xy[j]``
    (robots with radius 0 or no position: none)."""
    from matplotlib.patches import Circle
    drawn = False
    for j, ((x, y), r) in enumerate(zip(np.asarray(xy, dtype=float).reshape(-1, 2),
                                        np.asarray(radius, dtype=float).reshape(-1), strict=False)):
        if r > 0 and np.isfinite(x) and np.isfinite(y):
            c = colours[j % len(colours)]
            ax.add_patch(Circle((x, y), r, facecolor=c, edgecolor=c, alpha=0.35, lw=1.2, zorder=2.5,
                                label=label if not drawn else None))
            drawn = True


def _save(plt: Any, fig: Any, path: str | Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def check_output_file(path: str | Path) -> Path:
    """``path`` as a Path if an image can be written there; else ValueError with one line."""
    out = Path(path)
    if out.is_dir():
        raise ValueError(f"'{out}' is a folder: give a file name, e.g. '{out / 'plot.png'}'")
    folder = out.parent
    if not folder.is_dir():
        raise ValueError(f"output folder '{folder}' does not exist")
    existed = out.exists()
    try:  # the only sure test: open it (an existing file is not truncated; a new one is removed)
        os.close(os.open(out, os.O_WRONLY | (0 if existed else os.O_CREAT | os.O_EXCL)))
    except OSError as exc:
        raise ValueError(f"cannot write '{out}': {exc.strerror}") from None
    if not existed:
        out.unlink()
    return out


def plot_schedule(path: str, states0: np.ndarray, radius: Sequence[float] | np.ndarray,
                  charge_to_mass: Sequence[float] | np.ndarray, schedule: Schedule,
                  field_magnitude: float, goals: np.ndarray | None = None,
                  names: Sequence[str] | None = None, title: str = "", arena: Arena | None = None,
                  body_radius: Sequence[float] | np.ndarray | float | None = None) -> str:
    """Draw every robot's trajectory, start, switch points and goal(s), plus the field panel;
    the arena under them and each robot's body disc (``body_radius`` [m]) at its start and end."""
    plt, fig, ax, axf = _figure((7.5, 9.0), (3.2, 1))
    draw_arena(ax, arena)
    states0 = np.atleast_2d(np.asarray(states0, dtype=float))
    r, qm = np.asarray(radius, dtype=float), np.asarray(charge_to_mass, dtype=float)  # as propagation reads them
    bz = schedule.signs.astype(float) * field_magnitude
    _, traj = sample(states0, r, qm, schedule.durations, bz, per_segment=200)
    sw = boundary_states(states0, r, qm, schedule.durations, bz)[1:-1]
    names = list(names) if names else [f"robot {j + 1}" for j in range(states0.shape[0])]
    colours = []
    for j in range(states0.shape[0]):
        line, = ax.plot(traj[:, j, 0], traj[:, j, 1], lw=1.8, label=f"{names[j]} path")
        c = line.get_color()
        colours.append(c)
        ax.plot(*states0[j, :2], "o", color=c, ms=8)
        yaw = states0[j, 2] - np.pi / 2
        ax.annotate("", xy=states0[j, :2] + 0.6 * np.array([np.cos(yaw), np.sin(yaw)]),
                    xytext=states0[j, :2], arrowprops=dict(arrowstyle="->", color=c, lw=1.5))
        if sw.size:
            ax.plot(sw[:, j, 0], sw[:, j, 1], "x", color=c, ms=7, mew=2)
    if body_radius is not None and np.any(np.asarray(body_radius) > 0):
        bodies = np.broadcast_to(np.asarray(body_radius, dtype=float), (states0.shape[0],))
        draw_bodies(ax, states0[:, :2], bodies, colours, "body (start, end)")
        draw_bodies(ax, traj[-1, :, :2], bodies, colours, None)
    ax.plot([], [], "ko", label="start (arrow: heading)")
    if sw.size:
        ax.plot([], [], "kx", mew=2, label="switch points")
    if goals is not None:
        g = np.atleast_2d(goals)
        ax.plot(g[:, 0], g[:, 1], "r*", ms=16, label="goal / meeting point")
    xy_axes(ax, title, 9)
    events = schedule.field_changes()
    t, sign = [e[0] for e in events], [e[1] for e in events]
    axf.step(t + [t[-1] * 1.05 + 1e-9], sign + [0], where="post", color="k", lw=1.5)
    field_axes(axf, "time [s]", "sign(Bz)")
    _save(plt, fig, path)
    return path


def plot_bag(bag_path: str | Path, out: Path, title: str, arena: Arena | None = None,
             body_radius: Sequence[float] | None = None) -> None:
    """Read the run recorded in ``bag_path`` and draw it to ``out`` (checked first), over ``arena``
    (else the bag's /map, if it has one)."""
    check_output_file(out)
    from microdubins_ros.bag.reader import BagReader
    from microdubins_ros.bag.trajectory import load_run
    with BagReader(str(bag_path)) as bag:
        data = load_run(bag)
    draw_run(data, out, title, arena, body_radius)


def draw_run(data: Any, out: str | Path, title: str, arena: Arena | None = None,
             body_radius: Sequence[float] | None = None) -> None:
    """Render :class:`RunData` to a PNG (Agg backend): the x-y plane above, sign(Bz) below; the
    arena (``arena``, else the run's /map) under the paths, and each robot's body disc (one
    ``body_radius`` for all, or one per robot [m]) at its first and last pose."""
    plt, fig, ax, axf = _figure((8, 9.5), (3, 1))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    if arena is not None:
        draw_arena(ax, arena)
    elif getattr(data, "map", None) is not None:
        draw_arena(ax, Arena(grid=data.map), "occupied (/map)")
    bodies = np.zeros(len(data.paths)) if not body_radius else np.resize(np.asarray(body_radius, float),
                                                                          len(data.paths))
    for k, (topic, plan) in enumerate(data.plans):
        xs, ys = zip(*plan, strict=True)
        ax.plot(xs, ys, "--", color="k", lw=0.9, zorder=3,
                label=f"planned ({topic if len(data.plans) == 1 else '/<name>/plan'})" if k == 0 else None)
    for i, path in enumerate(data.paths):
        if not path:
            continue
        c = colors[i % len(colors)]
        xs, ys = zip(*path, strict=True)
        ax.plot(xs, ys, "-", color=c, lw=1.8, label=f"{data.names[i]} (/robots/poses)")
        ax.plot(xs[0], ys[0], "o", color=c, ms=8, mec="k", label="start" if i == 0 else None)
        if bodies.size and bodies[i] > 0:
            draw_bodies(ax, [path[0], path[-1]], [bodies[i]] * 2, [c], "body (start, end)" if i == 0 else None)
        if data.switch_points[i]:
            sx, sy = zip(*data.switch_points[i], strict=True)
            ax.plot(sx, sy, "x", color="k", ms=7, mew=1.5, label="field switch" if i == 0 else None)
        if data.stop_points[i]:
            sx, sy = zip(*data.stop_points[i], strict=True)
            ax.plot(sx, sy, "s", mfc="none", mec=c, ms=9, mew=1.5, label="field off" if i == 0 else None)
    for j, (label, x, y) in enumerate(data.goals):
        ax.plot(x, y, "*", color="tab:red", ms=14, mec="k", zorder=4,
                label="goal / meeting point" if j == 0 else None)
        ax.annotate(label, (x, y), textcoords="offset points", xytext=(6, 6), fontsize=8)
    xy_axes(ax, f"{title}\ntrajectories ({len(data.paths)} robots, {len(data.switch_times)} switches)", 8)

    if data.field_times:
        end = max(data.end_time, data.field_times[-1])
        t = [min(0.0, data.field_times[0])] + list(data.field_times) + [end]
        s = [0] + list(data.field_signs) + [data.field_signs[-1]]
        axf.step(t, s, where="post", color="tab:purple", lw=1.6, label=f"sign(Bz) ({data.field_source})")
        axf.set_xlim(-0.02 * end, end * 1.02 + 1e-9)
        axf.legend(loc="upper right", fontsize=8)
    else:
        axf.text(0.5, 0.5, "no /field messages", ha="center", va="center", transform=axf.transAxes)
    field_axes(axf, "time since the first field change [s]", "field direction")
    _save(plt, fig, out)
