"""Campaigns: many seeded closed-loop trials of one stack config, swept over its parameters.

A campaign file (docs/campaigns.md) names a base config, the goals, the number of trials, the
seeds and a ``sweep:`` (a grid or a list of parameter sets).  ``read_campaign`` turns it into
``TrialSpec``s (one per sweep point × seed × trial), each a self-contained, picklable job, so
that a process pool or a Dask cluster can run them anywhere; ``run_trial`` runs one through
``core.closed_loop`` and returns its row.  A trial depends only on its spec: its seeds (the q/m
errors, the camera, the disturbance, the goals) come from ``SeedSequence([seed, trial])``, the
same at every sweep point (common random numbers: two points differ by their parameters only).
ROS-free; ``ValueError`` (a ``CampaignError``) names what is wrong in the file.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .closed_loop import ClosedLoop
from .rig_settings import TABLES, rig_from_blocks
from .units import NS_PER_S

#: Columns every row has, in order (the swept parameters come between ``point`` and ``seed``).
COLUMNS = ("point", "seed", "trial", "goal_x", "goal_y", "verdict", "final_error_m", "final_error_R", "T_s",
           "replans", "planning_ms", "reported_error_m", "sim_s", "sim_total_s", "wall_s", "reason")
#: Columns measured in wall time: machine-dependent, left out when two runs' tables are compared.
WALL_COLUMNS = ("planning_ms", "wall_s")
#: Keys a campaign file may have.
KEYS = {"base", "set", "trials", "seed", "seeds", "goals", "sweep", "warmup_goals", "timeout", "rest", "settle", "name"}


class CampaignError(ValueError):
    """A campaign file that cannot be run (the message names the problem)."""


@dataclass(frozen=True)
class TrialSpec:
    """One trial: its sweep point (index and parameter values), seed, trial number, the config's
    parameter blocks with the point's values set, and how goals are drawn."""

    point: int
    params: dict[str, Any]
    seed: int
    trial: int
    blocks: dict[str, dict[str, Any]]
    tracker: bool
    goals: dict[str, Any]
    warmup_goals: int = 0
    timeout: float = 300.0
    rest: float = 0.5
    settle: float = 1.0
    detector: bool = False  # the camera detector runs (on a rendered camera's frames)

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.point, self.seed, self.trial)


@dataclass
class Campaign:
    """The parsed campaign: its name, the swept parameter names, and every trial."""

    name: str
    swept: list[str]
    specs: list[TrialSpec] = field(default_factory=list)
    points: list[dict[str, Any]] = field(default_factory=list)

    def digest(self) -> str:
        """A hash of everything that decides the results (a resumed run must be the same campaign)."""
        text = json.dumps([[s.key, s.params, s.blocks, s.goals, s.warmup_goals, s.timeout, s.rest, s.settle]
                           for s in self.specs], sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _number(where: str, v: Any, lo: float, hi: float = math.inf, whole: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi \
            or (whole and float(v) != int(v)):
        kind = "a whole number" if whole else "a number"
        raise CampaignError(f"{where} must be {kind} in [{lo:g}, {hi:g}], got {v!r}")
    return float(v)


def _points(sweep: Any) -> list[dict[str, Any]]:
    """The sweep's parameter sets: a grid (``{grid: {k: [v...]}}`` or ``{k: [v...]}``: every
    combination, the first key slowest) or a list (``{list: [{k: v, ...}, ...]}`` or a YAML list)."""
    if sweep is None:
        return [{}]
    if isinstance(sweep, Mapping) and set(sweep) == {"list"}:
        sweep = sweep["list"]
    if isinstance(sweep, list):
        if not sweep or not all(isinstance(p, Mapping) for p in sweep):
            raise CampaignError("sweep: a list must hold at least one mapping of parameter: value")
        return [dict(p) for p in sweep]
    if not isinstance(sweep, Mapping):
        raise CampaignError(f"sweep must be a grid (mapping of parameter: [values]) or a list, got {sweep!r}")
    grid = sweep["grid"] if set(sweep) == {"grid"} else sweep
    if not isinstance(grid, Mapping) or not grid:
        raise CampaignError("sweep: grid must map each parameter to a list of values")
    names = list(grid)
    values = []
    for k in names:
        v = grid[k]
        if not isinstance(v, list) or not v:
            raise CampaignError(f"sweep: {k} must be a list of values, got {v!r}")
        values.append(v)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values)]


def _targets(name: str) -> list[tuple[str, str]]:
    """The (node, parameter) pairs a sweep key sets: ``node.name`` that node's, a bare name every
    node's that has it (e.g. ``coil_time_constant``: the simulator's, the planner's and the
    tracker bridge's, so the rig and what compensates for it change together)."""
    if "." in name:
        node, _, param = name.partition(".")
        if node not in TABLES or param not in TABLES[node]:
            raise CampaignError(f"sweep: unknown parameter {name!r} (known: {', '.join(_known())})")
        return [(node, param)]
    found = [(node, name) for node, table in TABLES.items() if name in table]
    if not found:
        raise CampaignError(f"sweep: unknown parameter {name!r} (known: {', '.join(_known())})")
    return found


def _known() -> list[str]:
    return sorted({k for t in TABLES.values() for k in t})


def apply_point(blocks: Mapping[str, Mapping[str, Any]], point: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The parameter blocks with the sweep point's values set (each in its node's own block)."""
    out = {k: dict(v) for k, v in blocks.items()}
    for name, value in point.items():
        for node, param in _targets(name):
            out.setdefault(node, {})[param] = value
    return out


def _goals(data: Any, n_robots: int) -> dict[str, Any]:
    if data is None:
        data = {"random": {}}
    if not isinstance(data, Mapping) or len(set(data) & {"random", "fixed", "fleet"}) != 1 \
            or set(data) - {"random", "fixed", "fleet"}:
        raise CampaignError("goals must be one of {random: {min, max, unit, box, fleet}}, {fixed: [[x, y], ...]}, "
                            "{fleet: [[[x, y], ...], ...]}")
    if "random" in data:
        r = dict(data["random"] or {})
        unknown = set(r) - {"min", "max", "unit", "box", "fleet", "separation"}
        if unknown:
            raise CampaignError(f"goals.random: unknown key(s) {sorted(unknown)}")
        lo = _number("goals.random.min", r.get("min", 2.0), 0.0)
        hi = _number("goals.random.max", r.get("max", 6.0), lo)
        unit = r.get("unit", "R")
        if unit not in ("R", "m"):
            raise CampaignError(f"goals.random.unit must be R or m, got {unit!r}")
        box = r.get("box")
        if box is not None:
            box = _number("goals.random.box", box, 0.0)
        fleet = bool(r.get("fleet", False))
        return {"kind": "random", "min": lo, "max": hi, "unit": unit, "box": box, "fleet": fleet,
                "separation": _number("goals.random.separation", r.get("separation", 1.0), 0.0)}
    kind = "fixed" if "fixed" in data else "fleet"
    items = data[kind]
    try:
        arr = [np.asarray(g, dtype=float).reshape(-1, 2) for g in items] if kind == "fleet" \
            else [np.asarray(g, dtype=float).reshape(1, 2) for g in items]
    except (TypeError, ValueError):
        raise CampaignError(f"goals.{kind} must be a list of {'[x, y]' if kind == 'fixed' else '[[x, y], ...]'}") \
            from None
    if not arr or not all(np.all(np.isfinite(a)) for a in arr):
        raise CampaignError(f"goals.{kind} must be a non-empty list of finite points")
    if kind == "fleet" and any(a.shape[0] != n_robots for a in arr):
        raise CampaignError(f"goals.fleet: every goal set needs one target per robot ({n_robots})")
    return {"kind": kind, "list": [a.tolist() for a in arr]}


def read_campaign(data: Any, base_blocks: Mapping[str, Mapping[str, Any]], tracker: bool, name: str = "campaign",
                  base_name: str = "", detector: bool = False) -> Campaign:
    """The ``Campaign`` of a parsed campaign file, on the base config's parameter blocks
    (``ros__parameters`` of each) and whether its tracker bridge and camera detector run;
    CampaignError if bad (every sweep point's config is checked here, before any trial runs)."""
    if not isinstance(data, Mapping):
        raise CampaignError("a campaign file must be a mapping (base, trials, seeds, goals, sweep, ...)")
    unknown = set(data) - KEYS
    if unknown:
        raise CampaignError(f"unknown key(s) {sorted(unknown)} (known: {', '.join(sorted(KEYS))})")
    trials = int(_number("trials", data.get("trials", 10), 1, 10_000_000, whole=True))
    seeds = data.get("seeds", [data.get("seed", 1)])
    if not isinstance(seeds, list) or not seeds:
        raise CampaignError(f"seeds must be a list of whole numbers, got {seeds!r}")
    seeds = [int(_number("seeds", s, 0, 2**32 - 1, whole=True)) for s in seeds]
    points = _points(data.get("sweep"))
    swept = list(dict.fromkeys(k for p in points for k in p))
    for name_ in swept:
        _targets(name_)
    extra = data.get("set") or {}
    if not isinstance(extra, Mapping) or not all(isinstance(v, Mapping) for v in extra.values()):
        raise CampaignError(f"set must map node names (/**, {', '.join(TABLES)}) to parameters")
    base_blocks = {k: dict(v) for k, v in base_blocks.items()}
    for node, values in extra.items():
        if node not in ("/**", *TABLES):
            raise CampaignError(f"set: unknown block {node!r} (/**, {', '.join(TABLES)})")
        base_blocks.setdefault(node, {}).update(values)
    tracker = tracker or "tracker_bridge" in extra
    detector = detector or "camera_detector" in extra
    try:
        rig0 = rig_from_blocks(base_blocks, tracker, detector)
    except (ValueError, OSError) as exc:
        raise CampaignError(f"base config {base_name}: {exc}") from None
    goals = _goals(data.get("goals"), rig0.fleet.n)
    warm = int(_number("warmup_goals", data.get("warmup_goals", 0), 0, 100, whole=True))
    timeout = _number("timeout", data.get("timeout", 300.0), 1e-3)
    rest = _number("rest", data.get("rest", 0.5), 0.0)
    settle = _number("settle", data.get("settle", 1.0), 0.0)
    camp = Campaign(str(data.get("name", name)), swept, points=points)
    for k, point in enumerate(points):
        blocks = apply_point(base_blocks, point)
        try:
            rig_from_blocks(blocks, tracker, detector)
        except (ValueError, OSError) as exc:
            raise CampaignError(f"sweep point {k + 1} {point}: {exc}") from None
        for s in seeds:
            for i in range(trials):
                camp.specs.append(TrialSpec(k, dict(point), s, i, copy.deepcopy(blocks), tracker, goals, warm,
                                            timeout, rest, settle, detector))
    return camp


def trial_seeds(seed: int, trial: int) -> tuple[int, int, int, int]:
    """(goals, q/m errors, camera, disturbance) seeds of trial ``trial`` under ``seed``."""
    a, b, c, d = (int(v) % (2**31 - 1) for v in np.random.SeedSequence([seed, trial]).generate_state(4))
    return a, b, c, d


def draw_goal(rng: np.random.Generator, here: np.ndarray, radius: np.ndarray, goals: Mapping[str, Any],
              k: int) -> np.ndarray:
    """The targets (M, 2) of goal number ``k``: random ones (a distance in [min, max] R or m from
    where each robot is, in a random direction, redrawn until inside the box and, for a fleet
    goal, ``separation`` R apart) or the ``k``-th of the fixed list (cycled)."""
    if goals["kind"] != "random":
        items = goals["list"]
        fixed: np.ndarray = np.asarray(items[k % len(items)], dtype=float).reshape(-1, 2)
        return fixed
    rows = here if goals["fleet"] else here[:1]
    scale = radius[:rows.shape[0]] if goals["unit"] == "R" else np.ones(rows.shape[0])
    for _ in range(10_000):
        d = rng.uniform(goals["min"], goals["max"], rows.shape[0]) * scale
        th = rng.uniform(-math.pi, math.pi, rows.shape[0])
        goal: np.ndarray = rows + d[:, None] * np.column_stack([np.cos(th), np.sin(th)])
        box = goals["box"]
        if box is not None and not np.all(np.abs(goal) <= box):
            continue
        if rows.shape[0] > 1:
            gaps = np.hypot(*(goal[:, None] - goal[None]).transpose(2, 0, 1)) + np.eye(len(goal)) * 1e9
            if gaps.min() < goals["separation"] * float(np.min(scale)):
                continue
        return goal
    raise CampaignError("goals.random: no goal inside the box found in 10,000 draws (a larger box?)")


def run_trial(spec: TrialSpec) -> dict[str, Any]:
    """Run one trial (its warm-up goals, then the measured one) on the closed-loop runner; its row."""
    wall0 = time.perf_counter()
    g_seed, qm_seed, cam_seed, dist_seed = trial_seeds(spec.seed, spec.trial)
    blocks = {k: dict(v) for k, v in spec.blocks.items()}
    blocks.setdefault("simulator", {}).update({"charge_to_mass_seed": qm_seed, "camera_seed": cam_seed,
                                               "disturbance_seed": dist_seed})
    rig = rig_from_blocks(blocks, spec.tracker, spec.detector)
    loop = ClosedLoop(rig)
    t0 = loop.now
    loop.run_until(loop.now + int(round(spec.settle * NS_PER_S)))
    rng = np.random.default_rng(g_seed)
    radius = rig.fleet.radius
    for w in range(spec.warmup_goals):
        loop.run_goal([tuple(p) for p in draw_goal(rng, loop.core.state[:, :2], radius, spec.goals,
                                                   -1 - w).tolist()], spec.timeout, spec.rest)
    goal = draw_goal(rng, loop.core.state[:, :2], radius, spec.goals, spec.trial)
    out = loop.run_goal([tuple(p) for p in goal.tolist()], spec.timeout, spec.rest)
    robots = list(range(goal.shape[0]))
    err_r = max(e / float(radius[r]) for e, r in zip(out.final_errors, robots, strict=True))
    row: dict[str, Any] = {"point": spec.point}
    row |= {k: v for k, v in spec.params.items()}
    row |= {"seed": spec.seed, "trial": spec.trial,
            "goal_x": ";".join(f"{v:.9g}" for v in goal[:, 0]), "goal_y": ";".join(f"{v:.9g}" for v in goal[:, 1]),
            "verdict": out.verdict, "final_error_m": out.final_error, "final_error_R": err_r, "T_s": out.T,
            "replans": out.replans, "planning_ms": out.planning_ms, "reported_error_m": out.reported_error,
            "sim_s": out.sim_time, "sim_total_s": (loop.now - t0) / NS_PER_S, "wall_s": time.perf_counter() - wall0,
            "reason": out.reason[:300]}
    return row


def tolerance_of(spec: TrialSpec) -> float:
    """The goal tolerance [m] of the trial's planner (what "within tolerance" means in its summary)."""
    return float(rig_from_blocks(spec.blocks, spec.tracker, spec.detector).planner.goal_tolerance)


def summary(rows: Sequence[Mapping[str, Any]], points: Sequence[Mapping[str, Any]],
            tolerance: Callable[[int], float]) -> list[dict[str, Any]]:
    """One summary per sweep point: trials, the share within tolerance (true error), verdicts,
    the true error / R quantiles, replans, T and planning time."""
    out = []
    for k, point in enumerate(points):
        mine = [r for r in rows if r["point"] == k]
        if not mine:
            continue
        err = np.array([r["final_error_m"] for r in mine], dtype=float)
        err_r = np.array([r["final_error_R"] for r in mine], dtype=float)
        reps = np.array([r["replans"] for r in mine], dtype=float)
        verdicts: dict[str, int] = {}
        for r in mine:
            verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
        q = np.nanpercentile(err_r, [50, 90, 95, 99, 100]) if np.isfinite(err_r).any() else [math.nan] * 5
        ok = err <= tolerance(k) + 1e-12
        out.append({"point": k, **point, "trials": len(mine), "within_tolerance": float(ok.mean()),
                    "verdicts": dict(sorted(verdicts.items())),
                    "error_R_median": float(q[0]), "error_R_p90": float(q[1]), "error_R_p95": float(q[2]),
                    "error_R_p99": float(q[3]), "error_R_max": float(q[4]),
                    "replans_mean": float(reps.mean()), "replans_max": int(reps.max()),
                    "T_median_s": float(np.nanmedian([r["T_s"] for r in mine])),
                    "planning_ms_median": float(np.median([r["planning_ms"] for r in mine])),
                    "sim_s_total": float(sum(r["sim_s"] for r in mine)),
                    "wall_s_total": float(sum(r["wall_s"] for r in mine))})
    return out


def summary_table(rows: Sequence[Mapping[str, Any]], swept: Sequence[str]) -> str:
    """The summaries as a Markdown table (as in docs/benchmarks.md)."""
    head = ["point", *swept, "trials", "within tolerance", "verdicts", "error / R: median, p90, p95, p99, max",
            "replans mean (max)", "T median [s]", "planning median [ms]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in rows:
        verdicts = ", ".join(f"{n} {v}" for v, n in s["verdicts"].items())
        q = ", ".join(f"{s[k]:.4f}" for k in ("error_R_median", "error_R_p90", "error_R_p95", "error_R_p99",
                                              "error_R_max"))
        cells = [str(s["point"] + 1), *(f"{s.get(k, '')}" for k in swept), str(s["trials"]),
                 f"{100 * s['within_tolerance']:.1f} %", verdicts, q, f"{s['replans_mean']:.2f} ({s['replans_max']})",
                 f"{s['T_median_s']:.2f}", f"{s['planning_ms_median']:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
