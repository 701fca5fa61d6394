"""Fleet benchmark (run by hand): the fleet planner vs multistart CasADi/IPOPT on seeded suites.

    .venv/bin/pip install -e ".[bench]"      # CasADi, for the baseline
    .venv/bin/python bench/bench_fleet.py --markdown docs/benchmarks.md

Instances (issue 9): N robots, starts uniform in a 10 × 10 box with uniform heading, each target
start + U[−3, 3]², R = 1, turn rates ω = q/m · |B| (|B| = 1) uniform in [0.6, 1.6] with pairwise
spacing ≥ 0.4/N (rejection sampling).  Suites: n2, n3, n5, n10, n20 (N robots); ``close``
(N = 3, ω spaced by 1e-3: the planner should say so or take a long T); one suite per limit, each
N = 3: ``dwell`` (min_dwell 0.3 s), ``segments`` (max_segments 2N + 4), ``workspace`` (the
bounding box of starts and targets grown by 2 m = 2R) and ``distance`` (min_distance 0.3 m; starts
and targets 0.6 m apart).  Instance k of a suite is drawn from ``default_rng([seed, suite, k])``
alone, so ``--suite n5 --index 7`` reruns exactly one instance of the full run.  Issue 20's
suites n50, n100 and pair50 are drawn by ``fleet_instances.py`` (16 m box, targets 1–3 m, q/m
over [0.5, 1.5]: evenly spaced, or random with a pair 1.2e-4 apart) from the same kind of seed;
their time limit is 60 s (120 s at N = 100) and the baseline is not run there (none solved at N ≥ 10).

Every result is verified here, independently of the planner: exact propagation of the returned
durations and signs (``core.propagation``) to a residual ≤ 1e-9 R for every robot, and every
active limit (``Limits.violation`` when the planning package has it, and this file's own exact
checks: merged segment lengths and count, arc extreme points against the workspace, a
Lipschitz-certified minimum distance).  A result that fails verification counts as failed.

The baseline is the anchors' method: the time-scaled NLP (durations θ_1..θ_n ≥ 0 with
alternating directions from either first sign, minimise Σθ subject to every robot's exact end
position, closed-form arcs in CasADi symbols) by IPOPT from random starts, for a few segment
counts; the best point that passes the same verification wins.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from dataclasses import dataclass, field

import fleet_instances
import numpy as np
from bench_common import ipopt_options, sym_arc, write_section

from microdubins_ros.core.planning import Limits, Problem, solve
from microdubins_ros.core.propagation import boundary_states, propagate, states_at
from microdubins_ros.core.schedule import Schedule

#: Residual (per robot, relative to its radius) below which a robot counts as at its target.
RESIDUAL_TOL = 1e-9
#: Relative T margin within which ours counts as no worse than the baseline.
T_TOL = 1e-6
BOX, REACH, RATES = 10.0, 3.0, (0.6, 1.6)
#: Schedules on which this file's limit checks and ``Limits.violation`` disagree (reported).
DISAGREE: list[str] = []
CHECKED = [0]  # schedules checked by both


@dataclass(frozen=True)
class Suite:
    name: str
    n: int
    instances: int                 # default count
    about: str
    close: bool = False            # ω spaced by 1e-3 instead of ≥ 0.4/N
    limit: str | None = None       # which limit is active
    spacing: str | None = None     # drawn by fleet_instances (issue 20) with this q/m spacing


SUITES = [
    Suite("n2", 2, 20, "N = 2"),
    Suite("n3", 3, 20, "N = 3"),
    Suite("n5", 5, 20, "N = 5"),
    Suite("n10", 10, 5, "N = 10"),
    Suite("n20", 20, 3, "N = 20"),
    Suite("close", 3, 20, "N = 3, ω spaced by 1e-3", close=True),
    Suite("dwell", 3, 20, "N = 3, min_dwell 0.3 s", limit="dwell"),
    Suite("segments", 3, 20, "N = 3, max_segments 2N + 4 = 10", limit="segments"),
    Suite("workspace", 3, 20, "N = 3, workspace = box of starts and targets + 2 m", limit="workspace"),
    Suite("distance", 3, 20, "N = 3, min_distance 0.3 m", limit="distance"),
    Suite("n50", 50, 3, "N = 50, q/m evenly over [0.5, 1.5], 16 m box, targets 1–3 m", spacing="even"),
    Suite("n100", 100, 2, "N = 100, q/m evenly over [0.5, 1.5], 16 m box, targets 1–3 m", spacing="even"),
    Suite("pair50", 50, 2, "N = 50, q/m random over [0.5, 1.5] with a pair 1.2e-4 apart", spacing="pair"),
]
BY_NAME = {s.name: s for s in SUITES}


def default_time_limit(suite: Suite) -> float:
    """The planner's budget: the issue's time targets (≤ 2 s for N ≤ 5, 5 s at 10, 30 s at 20);
    5 s under a workspace or distance limit, which the bound ignores and the walks rarely meet
    (the baseline takes a median 7–10 s there)."""
    if suite.limit in ("workspace", "distance"):
        return 5.0
    if suite.spacing is not None:  # issue 20: 60 s at N = 50, 120 s at N = 100
        return 60.0 if suite.n <= 50 else 120.0
    return 2.0 if suite.n <= 5 else 5.0 if suite.n <= 10 else 30.0


@dataclass
class Instance:
    suite: str
    index: int
    problem: Problem

    @property
    def name(self) -> str:
        return f"{self.suite}#{self.index}"


def rates(rng: np.random.Generator, n: int, close: bool) -> np.ndarray:
    lo, hi = RATES
    if close:
        base = rng.uniform(lo, hi - 1e-3 * (n - 1))
        return rng.permutation(base + 1e-3 * np.arange(n))
    while True:  # rejection: at N = 20 about one draw in 1.4e4 is accepted (vectorised, fast)
        w = rng.uniform(lo, hi, (256, n))
        ok = np.min(np.diff(np.sort(w, axis=1), axis=1), axis=1) >= 0.4 / n if n > 1 else np.ones(256, bool)
        if ok.any():
            return w[np.argmax(ok)]


def apart(p: np.ndarray, d: float) -> bool:
    diff = p[:, None, :] - p[None, :, :]
    dist = np.hypot(diff[..., 0], diff[..., 1]) + np.eye(len(p)) * 1e9
    return bool(dist.min() >= d)


def make_instance(suite: Suite, k: int, seed: int) -> Instance:
    if suite.spacing is not None:
        spec = fleet_instances.Spec(suite.n, suite.spacing)
        return Instance(suite.name, k, fleet_instances.make(spec, [seed, SUITES.index(suite), k]))
    rng = np.random.default_rng([seed, SUITES.index(suite), k])
    n = suite.n
    while True:
        xy = rng.uniform(0.0, BOX, (n, 2))
        heading = rng.uniform(-math.pi, math.pi, n)
        goals = xy + rng.uniform(-REACH, REACH, (n, 2))
        if suite.limit != "distance" or (apart(xy, 0.6) and apart(goals, 0.6)):
            break
    omega = rates(rng, n, suite.close)
    limits = Limits()
    if suite.limit == "dwell":
        limits = Limits(min_dwell=0.3)
    elif suite.limit == "segments":
        limits = Limits(max_segments=2 * n + 4)
    elif suite.limit == "workspace":
        pts = np.vstack([xy, goals])
        lo, hi = pts.min(axis=0) - 2.0, pts.max(axis=0) + 2.0  # 2R: every robot's first circle fits
        limits = Limits(workspace=(float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))
    elif suite.limit == "distance":
        limits = Limits(min_distance=0.3)
    problem = Problem("fleet", np.c_[xy, heading], np.ones(n), omega, 1.0, goals, limits=limits)
    return Instance(suite.name, k, problem)


# ---------------------------------------------------------------------------------------------
# Independent verification of a schedule

def merged(durations: np.ndarray, signs: np.ndarray) -> list[tuple[float, int]]:
    """The physical segments: zero-length pieces dropped, equal neighbours joined."""
    out: list[list] = []
    for d, s in zip(np.asarray(durations, float), np.asarray(signs, float), strict=True):
        if d <= 0.0:
            continue
        if out and out[-1][1] == s:
            out[-1][0] += d
        else:
            out.append([float(d), int(s)])
    return [(d, s) for d, s in out]


def _swept(beta0: float, sign: int, phi: float, gamma: float) -> bool:
    """Whether the angle ``gamma`` lies on the arc from ``beta0`` turning ``phi`` ≥ 0 by ``sign``."""
    return phi >= 2 * math.pi or (sign * (gamma - beta0)) % (2 * math.pi) <= phi


def path_box(problem: Problem, durations: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """(x_min, y_min, x_max, y_max) of every robot's whole path, from the arcs' exact extremes."""
    bz = np.asarray(signs, float) * problem.field_magnitude
    states = boundary_states(problem.starts, problem.radius, problem.charge_to_mass, durations, bz)
    lo = states[:, :, :2].min(axis=(0, 1)).copy()
    hi = states[:, :, :2].max(axis=(0, 1)).copy()
    for k, (d, s) in enumerate(zip(durations, signs, strict=True)):
        if d <= 0 or s == 0:
            continue
        for i in range(problem.n):
            x, y, a = states[k, i]
            r = problem.radius[i]
            phi = problem.omega[i] * d
            cx, cy = x + s * r * math.cos(a), y + s * r * math.sin(a)
            beta0 = a + (math.pi if s > 0 else 0.0)  # angle of the robot seen from the centre
            for gamma, axis, ext in ((0.0, 0, 1), (math.pi, 0, -1), (0.5 * math.pi, 1, 1), (-0.5 * math.pi, 1, -1)):
                if _swept(beta0, int(s), phi, gamma):
                    v = (cx, cy)[axis] + ext * r
                    lo[axis], hi[axis] = min(lo[axis], v), max(hi[axis], v)
    return np.r_[lo, hi]


def min_distance_violation(problem: Problem, durations: np.ndarray, signs: np.ndarray,
                           d_min: float) -> str | None:
    """None if no two robots come closer than ``d_min`` at any time, certified: robot speeds
    R ω |B| bound how fast a distance changes, so between samples h apart it stays above
    (d_a + d_b − v h)/2; intervals whose bound dips below ``d_min`` are resampled finer."""
    bz = np.asarray(signs, float) * problem.field_magnitude
    speed = problem.radius * problem.omega
    T = float(np.sum(durations))
    iu, ju = np.triu_indices(problem.n, 1)
    vrel = speed[iu] + speed[ju]                                       # (P,)

    def dist(t: np.ndarray) -> np.ndarray:
        s = states_at(problem.starts, problem.radius, problem.charge_to_mass, durations, bz, t)
        return np.hypot(s[:, iu, 0] - s[:, ju, 0], s[:, iu, 1] - s[:, ju, 1])   # (K, P)

    h = 0.05 * d_min / float(vrel.max())
    todo = [(0.0, T, max(2, int(math.ceil(T / h)) + 1))]
    for _ in range(40):
        nxt = []
        for a, b, m in todo:
            t = np.linspace(a, b, m)
            d = dist(t)
            if d.min() < d_min - 1e-12:
                k, p = np.unravel_index(np.argmin(d), d.shape)
                return f"robots {iu[p] + 1} and {ju[p] + 1} {d[k, p]:.4g} m apart at t = {t[k]:.4g} s"
            step = t[1] - t[0]
            low = 0.5 * (d[:-1] + d[1:] - vrel[None, :] * step)
            for k in np.nonzero(np.any(low < d_min, axis=1))[0]:
                nxt.append((t[k], t[k + 1], 9))
        if not nxt:
            return None
        todo = nxt
    return "closest approach not certified"


def verify(problem: Problem, durations: np.ndarray, signs: np.ndarray) -> str | None:
    """None if the schedule reaches every target (residual ≤ 1e-9 R) and respects every limit,
    by this file's exact checks (and ``Limits.violation`` where the package has it)."""
    durations = np.asarray(durations, float)
    signs = np.asarray(signs, float)
    if durations.size == 0 or not np.all(np.isfinite(durations)) or np.any(durations < 0):
        return "no valid schedule"
    end = propagate(problem.starts, problem.radius, problem.charge_to_mass, durations,
                    signs * problem.field_magnitude)
    err = np.hypot(*(end[:, :2] - problem.goals).T) / problem.radius
    if err.max() > RESIDUAL_TOL:
        return f"residual {err.max():.2g} R"
    lim = problem.limits
    if not lim.active:
        return None
    why = []
    on = [d for d, s in merged(durations, signs) if s != 0]
    short_ = [d for d in on if d < lim.min_dwell * (1 - 1e-9)]
    if lim.min_dwell > 0 and short_:
        tiny = sum(d < 1e-9 for d in short_)
        why.append(f"{len(short_)} of {len(on)} segments < min_dwell {lim.min_dwell:g} s ({tiny} of them "
                   f"< 1e-9 s; longest short one {max(short_):.3g} s)")
    if lim.max_segments is not None and len(on) > lim.max_segments:
        why.append(f"{len(on)} segments > max_segments {lim.max_segments}")
    if lim.workspace is not None:
        box = path_box(problem, durations, signs)
        w = lim.workspace
        out = max(w[0] - box[0], w[1] - box[1], box[2] - w[2], box[3] - w[3])
        if out > 1e-9:
            why.append(f"path leaves the workspace by {out:.3g} m")
    if lim.min_distance > 0:
        v = min_distance_violation(problem, durations, signs, lim.min_distance)
        if v:
            why.append(v)
    checker = getattr(lim, "violation", None)  # the package's own check, where it has one
    if callable(checker):
        v = checker(problem, Schedule(durations, signs))
        CHECKED[0] += 1
        if bool(v) != bool(why):
            DISAGREE.append(f"{'only Limits.violation' if v else 'only this file'}: {v or '; '.join(why)}")
            if v:
                why.append(f"Limits.violation: {v}")
    return "; ".join(why) or None


# ---------------------------------------------------------------------------------------------
# The planner under test

@dataclass
class Outcome:
    ok: bool
    T: float = math.nan
    bound: float = math.nan
    time: float = math.nan          # s, wall clock of the whole call
    schedule_time: float = math.nan  # s, when the result says how long the schedule took
    note: str = ""


def _serve(conn, warm: Problem) -> None:
    """The planner's process: warm up (imports, caches), then plan every problem sent, timing
    the call alone; one BLAS thread, as ``microdubins fleet`` runs it (where the code has it)."""
    try:
        from microdubins_ros.core.blas_threads import single_blas_thread
        single_blas_thread()
    except ImportError:  # the planner's previous code
        pass
    solve(warm, time_limit=0.2)
    conn.send("ready")
    while True:
        job = conn.recv()
        if job is None:
            return
        problem, limit = job
        t = time.perf_counter()
        try:
            res = solve(problem, time_limit=limit)
        except ValueError as e:   # the planner refuses the problem (and says why)
            conn.send({"time": time.perf_counter() - t, "note": f"refused: {e}"})
            continue
        except Exception as e:  # noqa: BLE001 - a crash is a failed instance, not a failed benchmark
            conn.send({"time": time.perf_counter() - t, "note": f"raised {type(e).__name__}: {e}"})
            continue
        dt = time.perf_counter() - t
        conn.send({"time": dt, "success": bool(res.success), "T": float(res.T), "note": res.message,
                   "bound": float(res.lower_bound) if res.lower_bound is not None else math.nan,
                   "schedule_time": float(getattr(res, "schedule_time", math.nan) or math.nan),
                   "durations": np.asarray(res.durations, float), "signs": np.asarray(res.signs, float)})


class Planner:
    """The planner under test in one child process (spawned once and warmed), so that a call
    running far past its time limit can be stopped (its process killed, by pid, and a fresh one
    started) instead of stalling the benchmark; the timing is measured in the child."""

    def __init__(self, warm: Problem) -> None:
        import multiprocessing as mp
        self.ctx = mp.get_context("spawn")
        self.warm = warm
        self.killed = 0
        self._start()

    def _start(self) -> None:
        self.conn, child = self.ctx.Pipe()
        self.proc = self.ctx.Process(target=_serve, args=(child, self.warm), daemon=True)
        self.proc.start()
        child.close()
        if not self.conn.poll(120) or self.conn.recv() != "ready":
            raise RuntimeError("the planner process did not start")

    def run(self, inst: Instance, time_limit: float, hard_limit: float) -> Outcome:
        p = inst.problem
        self.conn.send((p, time_limit))
        if not self.conn.poll(hard_limit):
            self.proc.kill()
            self.proc.join()
            self.killed += 1
            self._start()
            return Outcome(False, time=hard_limit, note=f"stopped by the benchmark after {hard_limit:g} s "
                                                        f"(time limit {time_limit:g} s)")
        r = self.conn.recv()
        if "success" not in r:
            return Outcome(False, time=r["time"], note=r["note"])
        if not r["success"]:
            return Outcome(False, bound=r["bound"], time=r["time"], schedule_time=r["schedule_time"], note=r["note"])
        why = verify(p, r["durations"], r["signs"])
        if why:
            return Outcome(False, r["T"], r["bound"], r["time"], r["schedule_time"], f"fails verification: {why}")
        return Outcome(True, float(np.sum(r["durations"])), r["bound"], r["time"], r["schedule_time"], r["note"])

    def close(self) -> None:
        self.conn.send(None)
        self.proc.join(10)


# ---------------------------------------------------------------------------------------------
# The baseline: multistart time-scaled NLP, CasADi + IPOPT

class IpoptBaseline:
    """min Σθ s.t. every robot's closed-form end position = its target, θ ≥ 0 (≥ min_dwell),
    n segments alternating from a first sign given as a parameter; with a workspace or a
    minimum distance, smooth constraints at every arc's midpoint and end (the anchors'
    sampled-constraint transcription), the exact checks after.  One nlpsol per (N, n, limit)
    shape, built and run once outside the timing."""

    SAMPLES = (0.5, 1.0)   # fractions of each arc where the workspace / distance is imposed

    def __init__(self, starts: int, max_iter: int, start_time: float) -> None:
        import casadi as ca
        self.ca = ca
        self.starts = starts
        self.opts = ipopt_options({"ipopt.max_iter": max_iter, "ipopt.max_wall_time": start_time,
                                   "ipopt.constr_viol_tol": 1e-10})
        self.solvers: dict[tuple, object] = {}
        self.exits: dict[str, int] = {}
        self.iters: list[int] = []
        self.runs = 0
        self.valid = 0         # starts whose point passed verification
        self.close = 0         # starts within 1e-6 R of every target but not 1e-9 R

    @staticmethod
    def counts(p: Problem) -> list[int]:
        n = p.n
        c = {2 * n + 2, 4 * n}
        if p.limits.max_segments is not None:
            c = {min(v, p.limits.max_segments) for v in c}
        return sorted(c)

    @staticmethod
    def kind(p: Problem) -> str:
        return "workspace" if p.limits.workspace is not None else \
            "distance" if p.limits.min_distance > 0 else "plain"

    def _solver(self, N: int, n: int, kind: str):
        """(nlpsol, lbg, ubg) of N robots, n segments; parameters: x, y, α, R, ω, goal x, goal y
        (N each), first sign, workspace box (4), minimum distance."""
        key = (N, n, kind)
        if key in self.solvers:
            return self.solvers[key]
        ca = self.ca
        th = ca.SX.sym("theta", n)
        par = ca.SX.sym("par", 7 * N + 6)
        x, y, a, R, w, gx, gy = (par[i * N:(i + 1) * N] for i in range(7))
        first, box, dmin = par[7 * N], par[7 * N + 1:7 * N + 5], par[7 * N + 5]
        ineq = []
        iu, ju = np.triu_indices(N, 1)
        for k in range(n):
            sign = first if k % 2 == 0 else -first
            if kind != "plain":
                for f in self.SAMPLES:
                    xs, ys, _ = sym_arc(ca, x, y, a, R, f * w * th[k], sign)
                    if kind == "workspace":
                        ineq += [xs - box[0], ys - box[1], box[2] - xs, box[3] - ys]
                    else:
                        ineq += [(xs[i] - xs[j]) ** 2 + (ys[i] - ys[j]) ** 2 - dmin ** 2
                                 for i, j in zip(iu, ju, strict=True)]
            x, y, a = sym_arc(ca, x, y, a, R, w * th[k], sign)
        g = ca.vertcat(x - gx, y - gy, *ineq)
        m = int(g.shape[0]) - 2 * N
        solver = ca.nlpsol("s", "ipopt", {"x": th, "p": par, "f": ca.sum1(th), "g": g}, self.opts)
        self.solvers[key] = (solver, np.zeros(2 * N + m), np.r_[np.zeros(2 * N), np.full(m, np.inf)])
        return self.solvers[key]

    @staticmethod
    def _par(p: Problem, first: float) -> np.ndarray:
        box = p.limits.workspace or (0.0, 0.0, 0.0, 0.0)
        return np.r_[p.starts[:, 0], p.starts[:, 1], p.starts[:, 2], p.radius, p.omega,
                     p.goals[:, 0], p.goals[:, 1], first, box, p.limits.min_distance]

    def warm_up(self, p: Problem) -> None:
        """Build the solvers of this problem's shapes and run each once, outside the timing."""
        for n in self.counts(p):
            key = (p.n, n, self.kind(p))
            if key not in self.solvers:
                solver, lbg, ubg = self._solver(*key)
                solver(x0=np.full(n, 0.5), p=self._par(p, 1.0), lbx=p.limits.min_dwell, ubx=np.inf,
                       lbg=lbg, ubg=ubg)

    def solve(self, p: Problem, rng: np.random.Generator) -> Outcome:
        """Every (segment count, first sign) from ``starts`` random θ ~ U[0, π/ω̄]^n; the
        shortest point that passes ``verify``."""
        upper = math.pi / float(np.mean(p.omega))
        points = []
        t = time.perf_counter()
        for n in self.counts(p):
            solver, lbg, ubg = self._solver(p.n, n, self.kind(p))
            for first in (1.0, -1.0):
                par = self._par(p, first)
                signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
                for _ in range(self.starts):
                    x0 = np.maximum(rng.uniform(0.0, upper, n), p.limits.min_dwell)
                    sol = solver(x0=x0, p=par, lbx=p.limits.min_dwell, ubx=np.inf, lbg=lbg, ubg=ubg)
                    st = solver.stats()
                    self.runs += 1
                    self.iters.append(int(st["iter_count"]))
                    self.exits[st["return_status"]] = self.exits.get(st["return_status"], 0) + 1
                    points.append((np.asarray(sol["x"], float).reshape(-1), signs))
        dt = time.perf_counter() - t
        # The point is checked, not IPOPT's exit status: θ ≥ −1e-9 (then clipped to 0), exact
        # propagation to 1e-9 R and every limit, shortest first.
        cands = []
        for x, signs in points:
            if not np.all(np.isfinite(x)) or x.min() < -1e-9:
                continue
            x = np.clip(x, 0.0, None)
            end = propagate(p.starts, p.radius, p.charge_to_mass, x, signs * p.field_magnitude)
            err = float(np.max(np.hypot(*(end[:, :2] - p.goals).T) / p.radius))
            if err <= RESIDUAL_TOL:
                cands.append((float(x.sum()), x, signs))
            elif err <= 1e-6:
                self.close += 1
        cands.sort(key=lambda c: c[0])
        best, why = None, "no start reached every target"
        for T, x, signs in cands:
            v = verify(p, x, signs) if p.limits.active else None
            if v is None:
                best = T
                break
            why = f"no point respects the limits (shortest: {v})" if why.startswith("no start") else why
        self.valid += len(cands)
        if best is None:
            return Outcome(False, time=dt, note=why)
        return Outcome(True, best, time=dt)


# ---------------------------------------------------------------------------------------------
# The run and the tables

@dataclass
class Row:
    inst: Instance
    ours: Outcome
    base: Outcome | None = None


@dataclass
class SuiteRun:
    suite: Suite
    time_limit: float
    rows: list[Row] = field(default_factory=list)


def pct(v: np.ndarray, q: float) -> float:
    return float(np.percentile(v, q)) if v.size else math.nan


def fmt(v: float, spec: str = ".3f") -> str:
    return "—" if not math.isfinite(v) else format(v, spec)


def med(v: np.ndarray) -> float:
    return float(np.median(v)) if v.size else math.nan


def short(msg: str, n: int = 160) -> str:
    msg = " ".join(msg.split()).rstrip(".")
    return msg if len(msg) <= n else msg[:n - 1] + "…"


def suite_table(run: SuiteRun, starts: int | None) -> str:
    s, rows = run.suite, run.rows
    baseline = None
    if starts is not None and rows:
        counts = ", ".join(map(str, IpoptBaseline.counts(rows[0].inst.problem)))
        baseline = f"IPOPT, {starts} starts × 2 first signs × n ∈ {{{counts}}}"
    K = len(rows)
    ok = [r for r in rows if r.ours.ok]
    T = np.array([r.ours.T for r in ok])
    with_bound = [r for r in ok if math.isfinite(r.ours.bound) and r.ours.bound > 0]
    bound = np.array([r.ours.bound for r in with_bound])
    gap = np.array([100 * (r.ours.T / r.ours.bound - 1) for r in with_bound])
    tt = np.array([r.ours.time for r in rows])
    st = np.array([r.ours.schedule_time for r in rows if math.isfinite(r.ours.schedule_time)])
    lines = [f"\n**{s.name}** ({s.about}; {K} instances; planner time limit {run.time_limit:g} s)\n",
             "| method | solved | median T [s] | median bound [s] | gap median / p90 / max | "
             "time median / max [s] | ours ≤ baseline |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    sched = f" (schedule {fmt(med(st), '.2f')} / {fmt(st.max(), '.2f')})" if st.size else ""
    gaps = (f"{fmt(med(gap), '.2f')} / {fmt(pct(gap, 90), '.2f')} / {fmt(gap.max(), '.2f')} %"
            if gap.size else "—")
    if gap.size < len(ok):
        gaps += f" ({len(ok) - gap.size} without bound)"
    both = [r for r in rows if r.base is not None and r.ours.ok and r.base.ok]
    no_worse = sum(r.ours.T <= r.base.T * (1 + T_TOL) for r in both)
    cmp = f"{no_worse} / {len(both)}" if baseline else "—"
    stopped = sum(r.ours.note.startswith("stopped by the benchmark") for r in rows)
    if stopped:
        sched += f" ({stopped} stopped)"
    lines.append(f"| ours | {len(ok)}/{K} | {fmt(med(T))} | {fmt(med(bound))} | {gaps} | "
                 f"{fmt(med(tt), '.2f')} / {fmt(tt.max(), '.2f')}{sched} | {cmp} |")
    if baseline:
        bok = [r for r in rows if r.base.ok]
        bT = np.array([r.base.T for r in bok])
        bt = np.array([r.base.time for r in rows])
        lines.append(f"| {baseline} | {len(bok)}/{K} | {fmt(med(bT))} | — | — | "
                     f"{fmt(med(bt), '.2f')} / {fmt(bt.max(), '.2f')} | |")
    notes = []
    if both:
        ratio = np.array([r.base.T / r.ours.T for r in both])
        notes.append(f"T_baseline / T_ours on the {len(both)} instances both solved: median "
                     f"{np.median(ratio):.3f}, min {ratio.min():.3f}, max {ratio.max():.3f}.")
    worse = [r for r in both if r.ours.T > r.base.T * (1 + T_TOL)]
    if worse:
        notes.append("**Baseline shorter** on " + ", ".join(
            f"{r.inst.name} (ours {r.ours.T:.4f} s, baseline {r.base.T:.4f} s)" for r in worse) + ".")
    only = [r for r in rows if r.base is not None and r.base.ok and not r.ours.ok]
    if only:
        notes.append("Solved by the baseline only: " + ", ".join(
            f"{r.inst.name} ({r.base.T:.4f} s)" for r in only) + ".")
    broken = [r for r in rows if r.base is not None and r.base.ok and math.isfinite(r.ours.bound)
              and r.base.T < r.ours.bound * (1 - 1e-9)]
    if broken:
        notes.append("**Bound above a feasible T** (not a lower bound): " + ", ".join(
            f"{r.inst.name} (bound {r.ours.bound:.6f} s > baseline {r.base.T:.6f} s)" for r in broken) + ".")
    fails: dict[str, list[str]] = {}
    for r in rows:
        if not r.ours.ok:
            fails.setdefault(short(r.ours.note), []).append(r.inst.name)
    for msg, names in fails.items():
        notes.append(f"Ours failed on {', '.join(names)}: {msg}.")
    if baseline:
        bfails: dict[str, list[str]] = {}
        for r in rows:
            if not r.base.ok:
                bfails.setdefault(short(r.base.note), []).append(r.inst.name)
        for msg, names in bfails.items():
            notes.append(f"Baseline failed on {', '.join(names)}: {msg}.")
    if s.close and ok:
        named = [r for r in ok if "nearly" in r.ours.note]
        notes.append(f"Ours' T on the close-rate instances it solved: {', '.join(f'{r.ours.T:.0f}' for r in ok)} s; "
                     f"its message names the nearly equal rates on {len(named)} of {len(ok)}"
                     + (f", e.g. {named[0].inst.name}: \"{short(named[0].ours.note, 600)}\"." if named else "."))
    return "\n".join(lines) + ("\n\n" + "\n".join(notes) if notes else "")


def summary(runs: list[SuiteRun], baseline: bool) -> str:
    """One row per suite: who solved how many, ours' gap and time, the baseline's, the comparison."""
    lines = ["\n| suite | N | instances | ours solved | baseline solved | gap median / p90 / max | "
             "ours time median / max [s] | baseline time median [s] | ours ≤ baseline |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for run in runs:
        rows = run.rows
        ok = [r for r in rows if r.ours.ok]
        gap = np.array([100 * (r.ours.T / r.ours.bound - 1) for r in ok
                        if math.isfinite(r.ours.bound) and r.ours.bound > 0])
        tt = np.array([r.ours.time for r in rows])
        gaps = f"{fmt(med(gap), '.2f')} / {fmt(pct(gap, 90), '.2f')} / {fmt(gap.max(), '.2f')} %" if gap.size else "—"
        if baseline:
            both = [r for r in rows if r.ours.ok and r.base.ok]
            no_worse = sum(r.ours.T <= r.base.T * (1 + T_TOL) for r in both)
            b = (f"{sum(r.base.ok for r in rows)}/{len(rows)}", fmt(med(np.array([r.base.time for r in rows])), ".2f"),
                 f"{no_worse} / {len(both)}")
        else:
            b = ("—", "—", "—")
        lines.append(f"| {run.suite.name} | {run.suite.n} | {len(rows)} | {len(ok)}/{len(rows)} | {b[0]} | {gaps} | "
                     f"{fmt(med(tt), '.2f')} / {fmt(tt.max(), '.2f')} | {b[1]} | {b[2]} |")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> tuple[str, list[SuiteRun]]:
    suites = [BY_NAME[n] for n in args.suite]
    base = None
    if not args.no_baseline:
        try:
            base = IpoptBaseline(args.baseline_starts, args.baseline_iter, args.baseline_start_time)
        except ImportError:
            print("casadi not installed: pip install -e '.[bench]' for the baseline (or --no-baseline)",
                  file=sys.stderr)
            raise SystemExit(1) from None
    planner = Planner(make_instance(BY_NAME["n2"], 10**6, args.seed).problem)
    runs = []
    for s in suites:
        limit = args.time_limit if args.time_limit is not None else default_time_limit(s)
        count = args.instances if args.instances is not None else s.instances
        sr = SuiteRun(s, limit)
        for k in (args.index if args.index is not None else range(count)):
            inst = make_instance(s, k, args.seed)
            o = planner.run(inst, limit, args.hard_limit if args.hard_limit is not None else 2 * limit + 20)
            row = Row(inst, o)
            if base is not None and s.spacing is not None:  # it solved none of n10, n20 (issue 9's run)
                row.base = Outcome(False, note=f"not run at N = {s.n}: the baseline solves none at N >= 10")
            elif base is not None:
                base.warm_up(inst.problem)  # builds its solvers once, outside the timing
                row.base = base.solve(inst.problem, np.random.default_rng([args.seed, SUITES.index(s), k, 1]))
            sr.rows.append(row)
            b = row.base
            print(f"{inst.name}: ours {'ok' if o.ok else 'FAIL'} T={fmt(o.T, '.4f')} bound={fmt(o.bound, '.4f')} "
                  f"{o.time:.2f}s" + (f" | baseline {'ok' if b.ok else 'FAIL'} T={fmt(b.T, '.4f')} {b.time:.2f}s"
                                      if b else "") + ("" if o.ok else f" | {short(o.note, 100)}"),
                  file=sys.stderr, flush=True)
        runs.append(sr)
    planner.close()
    starts = args.baseline_starts if base is not None else None
    text = summary(runs, base is not None) + "\n" + "\n".join(suite_table(r, starts) for r in runs)
    both = [r for run_ in runs for r in run_.rows if r.base is not None and r.base.ok and math.isfinite(r.ours.bound)]
    if both and not any(r.base.T < r.ours.bound * (1 - 1e-9) for r in both):
        text += (f"\n\nEvery certified bound is ≤ the baseline's T wherever both exist ({len(both)} instances): "
                 "no bound contradicted by an independent feasible schedule.")
    if CHECKED[0] and not DISAGREE:
        text += (f"\nThis file's exact limit checks and Limits.violation agreed on all {CHECKED[0]} schedules "
                 "checked under an active limit.")
    if DISAGREE:
        text += ("\n\n**This file's limit checks and Limits.violation disagree** on " + str(len(DISAGREE)) +
                 " schedules: " + "; ".join(short(d, 200) for d in DISAGREE[:5]) + ".")
    if base is not None and base.runs:
        ex = ", ".join(f"{k} {100 * v / base.runs:.1f} %" for k, v in
                       sorted(base.exits.items(), key=lambda e: -e[1]))
        text += (f"\n\nIPOPT over all {base.runs} starts: {ex}; {base.valid} points reached every "
                 f"target to 1e-9 R, {base.close} more only to 1e-6 R; median "
                 f"{np.median(base.iters):.0f} iterations per start.")
    return text, runs


def suite_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["all"]:
        return [s.name for s in SUITES]
    bad = [n for n in names if n not in BY_NAME]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"unknown suite {', '.join(bad) or repr(text)} (choose all or a "
                                         f"comma-separated list of {', '.join(BY_NAME)})")
    return names


def positive(kind):
    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a {'whole ' if kind is int else ''}number: {text!r}") from None
        if not (v > 0 and math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
        return v
    return parse


def index_list(text: str) -> list[int]:
    try:
        v = [int(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of whole numbers: {text!r}") from None
    if any(k < 0 for k in v):
        raise argparse.ArgumentTypeError("instance indices must be >= 0")
    return v


def planner_source() -> str:
    """Which planner code ran: the git revision of the imported package (and whether its
    files differ from it), or its path when it is not in a git checkout."""
    import subprocess

    import microdubins_ros
    pkg = microdubins_ros.__path__[0]
    try:
        rev = subprocess.run(["git", "-C", pkg, "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", pkg, "status", "--porcelain", "--", "."], capture_output=True,
                               text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return f"microdubins_ros from {pkg} (not a git checkout)"
    return f"microdubins_ros at {rev}" + (" with uncommitted changes" if dirty else "")


class Parser(argparse.ArgumentParser):
    def error(self, message: str):
        """Bad arguments: one line and exit status 2 (no usage block)."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    ap = Parser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--suite", type=suite_list, default=[s.name for s in SUITES],
                    help=f"all (default) or a comma-separated list of {', '.join(BY_NAME)}")
    ap.add_argument("--instances", type=positive(int), default=None,
                    help="instances per suite (default: 20 where N <= 5, i.e. every suite but "
                         "n10 (5) and n20 (3))")
    ap.add_argument("--index", type=index_list, default=None,
                    help="run only these instance indices of each chosen suite (e.g. 7 or 0,3)")
    ap.add_argument("--time-limit", type=positive(float), default=None,
                    help="the planner's time limit [s] (default: 2 for N <= 5, 5 at N = 10, 30 at N = 20)")
    ap.add_argument("--hard-limit", type=positive(float), default=None,
                    help="stop the planner after this many seconds, a failure (default: 2 x time limit + 20)")
    ap.add_argument("--no-baseline", action="store_true", help="skip CasADi/IPOPT")
    ap.add_argument("--baseline-starts", type=positive(int), default=20,
                    help="IPOPT random starts per segment count and first sign (default 20)")
    ap.add_argument("--baseline-iter", type=positive(int), default=300,
                    help="IPOPT max_iter per start (default 300)")
    ap.add_argument("--baseline-start-time", type=positive(float), default=1.0,
                    help="IPOPT max_wall_time per start [s] (default 1)")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--markdown", metavar="FILE",
                    help="also write the tables into this Markdown file's fleet section (others are kept)")
    args = ap.parse_args(argv)
    t0 = time.time()
    load0 = os.getloadavg()[0]
    text, _ = run(args)
    load = f"load average {load0:.1f} at the start, {os.getloadavg()[0]:.1f} at the end"
    cmd = " ".join([".venv/bin/python", "bench/bench_fleet.py", *argv])
    header = (f"## Fleet planner (issue 9)\n\nCommand: `{cmd}`\n"
              f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}, "
              f"2 cores, run serially ({load}); wall time {time.time() - t0:.0f} s; planner: {planner_source()}.\n")
    print(header + text)
    if args.markdown:
        write_section(args.markdown, header + text + NOTES, BEGIN, END)


NOTES = """

Reading the tables: "solved" counts results that pass this benchmark's own verification (exact
propagation, residual ≤ 1e-9 R for every robot, every active limit checked exactly, by this
file and by `Limits.violation`); T, bound and gap are over the instances ours solved, gap =
T / certified lower bound − 1 (under a limit the planner's bound ignores the limit, so a large
gap there is partly the bound's).  The planner's time limit is the issue's target for its N
(2 s for N ≤ 5, 5 s at 10, 30 s at 20; 5 s under a workspace or distance limit, where the
baseline takes longer still); it runs in one spawned, warmed-up worker process and is
timed there (the whole call: schedule and certificate; "schedule" is `PlanResult.schedule_time`,
when the returned schedule was found); a call past 2 × its limit + 20 s would be stopped and
count as failed.  The baseline is the anchors' time-scaled NLP in CasADi (durations θ ≥ 0 in
seconds, alternating directions, closed-form arcs, exact AD derivatives,
`bench_common.IPOPT_OPTIONS` plus constr_viol_tol 1e-10, max_iter 300 and max_wall_time 1 s per
start), from 20 random starts θ ~ U[0, π/ω̄]^n for each segment count n and each first sign
(80 starts per instance), each solver built and run once outside the timing; min_dwell is its
lower bound on θ, max_segments caps n, and workspace / min_distance are imposed at every arc's
midpoint and end (then checked exactly, as ours); its time is all its starts.  "ours ≤
baseline" counts instances both solved where ours is shorter or within 1e-6 (relative).
Instance names are suite#k (k from 0): `--suite S --index k` with the same seed reruns one.
"""

BEGIN, END = "<!-- fleet:begin -->", "<!-- fleet:end -->"


if __name__ == "__main__":
    main()
