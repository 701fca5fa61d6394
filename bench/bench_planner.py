"""Planner benchmark (run by hand): ours vs SLSQP and CasADi/IPOPT on a seeded random suite.

    .venv/bin/pip install -e ".[bench]"      # CasADi, for the peer
    .venv/bin/python bench/bench_planner.py --write docs/benchmarks.md

Suite: random single-robot instances (start angle, reachable goal, p in 2..8) and random
two-robot rendezvous instances (identical robots, p in 2..8).  Every method solves the same
time-scaled NLP; the best T any method found per instance is the reference, and a method
"reaches the optimum" on an instance when its T is within 1e-6 of that reference.
"""
from __future__ import annotations

import argparse
import math
import platform
import sys
import time
from dataclasses import dataclass

import numpy as np
from bench_common import ipopt_options, sym_arc, write_section

from microdubins_ros.core.model import RobotState
from microdubins_ros.core.planning import plan_min_time
from microdubins_ros.core.planning.point_exact import smallest_p
from microdubins_ros.core.rendezvous import common_displacement, plan_rendezvous
from microdubins_ros.core.time_scaling import (
    TWO_PI,
    meeting_constraint,
    multistart,
    random_seeds,
    single_robot_constraint,
)

TOL = 1e-6


@dataclass
class Instance:
    kind: str                     # "single" or "rendezvous"
    p: int
    states0: np.ndarray           # (N, 3)
    goal: np.ndarray | None       # (2,) for single

    def signs(self) -> np.ndarray:
        return 1.0 - 2.0 * (np.arange(2 * self.p) % 2)

    def constraint(self):
        if self.kind == "single":
            return single_robot_constraint(*self.states0[0], *self.goal, self.signs())
        return meeting_constraint(self.states0, np.ones(2), np.ones(2), self.signs())


def make_suite(n_single: int, n_rdv: int, seed: int) -> list[Instance]:
    rng = np.random.default_rng(seed)
    suite: list[Instance] = []
    while len(suite) < n_single:
        p = int(rng.integers(2, 9))
        a0 = rng.uniform(-math.pi, math.pi)
        g = rng.uniform(-2.5 * p, 2.5 * p, 2)
        if math.hypot(*g) > 1e-6 and smallest_p(0, 0, a0, *g) <= p:
            suite.append(Instance("single", p, np.array([[0.0, 0.0, a0]]), g))
    while len(suite) < n_single + n_rdv:
        p = int(rng.integers(2, 9))
        s = np.array([[0.0, 0.0, rng.uniform(-math.pi, math.pi)],
                      [*rng.uniform(-2.0 * p, 2.0 * p, 2), rng.uniform(-math.pi, math.pi)]])
        d = common_displacement(np.asarray(s, dtype=float), np.array([1.0, 1.0]))
        if d is not None and smallest_p(0, 0, 0, d.real, d.imag) <= p:
            suite.append(Instance("rendezvous", p, s, None))
    return suite


def ours(inst: Instance) -> tuple[float, float]:
    t = time.perf_counter()
    if inst.kind == "single":
        r = plan_min_time(inst.states0[0], inst.goal, p=inst.p)
    else:
        r = plan_rendezvous([RobotState(*s) for s in inst.states0], p=inst.p)
    dt = time.perf_counter() - t
    return (r.T if r.success else math.inf), dt


def slsqp(inst: Instance, starts: int, rng: np.random.Generator) -> tuple[float, float]:
    seeds = random_seeds(2 * inst.p, starts, rng, math.pi)
    t = time.perf_counter()
    out = multistart(inst.constraint(), 2 * inst.p, seeds, TWO_PI)
    dt = time.perf_counter() - t
    return (out.T if out.success else math.inf), dt


class CasadiPeer:
    """The same time-scaled NLP in CasADi (closed-form arcs, exact derivatives) with IPOPT."""

    def __init__(self) -> None:
        import casadi as ca
        self.ca = ca
        self.solvers: dict[tuple[str, int], object] = {}
        self.exits: dict[tuple[str, bool], int] = {}   # (IPOPT return status, valid point) → starts
        self.iters: list[int] = []                       # IPOPT iterations of every start
        self.wall = 0.0                                  # timed seconds of every start

    def _solver(self, kind: str, p: int):
        key = (kind, p)
        if key in self.solvers:
            return self.solvers[key]
        ca = self.ca
        th = ca.SX.sym("theta", 2 * p)
        par = ca.SX.sym("par", 6)

        def end(x, y, a):
            for i in range(2 * p):
                x, y, a = sym_arc(ca, x, y, a, 1.0, th[i], 1.0 if i % 2 == 0 else -1.0)
            return ca.vertcat(x, y)

        if kind == "single":
            g = end(par[0], par[1], par[2]) - par[3:5]
        else:
            g = end(par[0], par[1], par[2]) - end(par[3], par[4], par[5])
        nlp = {"x": th, "p": par, "f": ca.sum1(th), "g": g}
        # bench_common.IPOPT_OPTIONS: bound_relax_factor 0 (else θ ≈ −1e-8 fails the θ ≥ −1e-9
        # check below), tol 1e-8 (T only has to match within 1e-6; the residual is checked on
        # the point), max_iter 200, no multipliers.
        self.solvers[key] = ca.nlpsol("s", "ipopt", nlp, ipopt_options())
        return self.solvers[key]

    @staticmethod
    def _par(inst: Instance) -> np.ndarray:
        return (np.r_[inst.states0[0], inst.goal, 0.0] if inst.kind == "single"
                else inst.states0.reshape(-1))

    def warm_up(self, inst: Instance) -> None:
        """Build the solver of (kind, p) and run it once, outside the timing."""
        self._solver(inst.kind, inst.p)(x0=np.full(2 * inst.p, 1.0), p=self._par(inst),
                                         lbx=0.0, ubx=TWO_PI, lbg=0.0, ubg=0.0)

    def solve(self, inst: Instance, starts: int, rng: np.random.Generator) -> tuple[float, float]:
        solver = self._solver(inst.kind, inst.p)
        par = self._par(inst)
        seeds = random_seeds(2 * inst.p, starts, rng, math.pi)
        out = []
        t = time.perf_counter()
        for x0 in seeds:
            sol = solver(x0=x0, p=par, lbx=0.0, ubx=TWO_PI, lbg=0.0, ubg=0.0)
            st = solver.stats()
            out.append((np.asarray(sol["x"]).reshape(-1), st["return_status"]))
            self.iters.append(int(st["iter_count"]))
        dt = time.perf_counter() - t
        self.wall += dt
        # The point is checked, not the exit status: IPOPT can return θ < 0 or an infeasible
        # point (e.g. "Infeasible_Problem_Detected"); a valid point counts whatever the status.
        con = inst.constraint()
        best = math.inf
        for x, status in out:
            ok = (np.all(np.isfinite(x)) and x.min() >= -1e-9 and x.max() <= TWO_PI + 1e-9
                  and np.max(np.abs(con(np.clip(x, 0.0, None))[0])) <= 1e-8)
            self.exits[(status, bool(ok))] = self.exits.get((status, bool(ok)), 0) + 1
            if ok:
                best = min(best, float(np.clip(x, 0.0, None).sum()))
        return best, dt


def run(args: argparse.Namespace) -> str:
    suite = make_suite(args.single, args.rendezvous, args.seed)
    methods: dict[str, list[tuple[float, float]]] = {}
    rng = np.random.default_rng(args.seed + 1)

    for inst in suite[:5]:
        ours(inst)  # warm-up (imports, caches)
    methods["ours (closed form)"] = [ours(i) for i in suite]
    methods["SLSQP, 1 start"] = [slsqp(i, 1, rng) for i in suite]
    methods[f"SLSQP, {args.ref_starts} starts (reference)"] = [slsqp(i, args.ref_starts, rng) for i in suite]
    peer = None
    try:
        peer = CasadiPeer()
        for inst in suite:
            if (inst.kind, inst.p) not in peer.solvers:
                peer.warm_up(inst)  # build once per (kind, p) and run once, outside the timing
        methods["CasADi/IPOPT, 1 start"] = [peer.solve(i, 1, rng) for i in suite]
        methods["CasADi/IPOPT, 10 starts"] = [peer.solve(i, 10, rng) for i in suite]
    except ImportError:
        print("casadi not installed: pip install -e '.[bench]' for the peer", file=sys.stderr)

    best = np.min(np.array([[t for t, _ in m] for m in methods.values()]), axis=0)
    lines = []
    for kind in ("single", "rendezvous"):
        idx = [k for k, i in enumerate(suite) if i.kind == kind]
        lines.append(f"\n{kind} ({len(idx)} instances, p = 2..8)\n")
        lines.append("| method | median [ms] | p90 [ms] | reaches best T (±1e-6) | worst T − best |")
        lines.append("|---|---:|---:|---:|---:|")
        for name, res in methods.items():
            T = np.array([res[k][0] for k in idx])
            dt = np.array([res[k][1] for k in idx]) * 1e3
            diff = T - best[idx]
            hit = np.mean(diff <= TOL) * 100
            worst = np.max(diff)
            lines.append(f"| {name} | {np.median(dt):.3f} | {np.percentile(dt, 90):.3f} | {hit:.1f} % | "
                         f"{'inf (failed)' if not math.isfinite(worst) else f'{worst:.2e}'} |")
    ours_ms = np.median([t for _, t in methods["ours (closed form)"]]) * 1e3
    text = "\n".join(lines)
    if "CasADi/IPOPT, 10 starts" in methods:
        peer_ms = np.median([t for _, t in methods["CasADi/IPOPT, 10 starts"]]) * 1e3
        text += (f"\n\nSpeed-up of ours over the ten-start CasADi peer (medians, whole suite): "
                 f"{peer_ms / ours_ms:.0f}x ({peer_ms:.2f} ms vs {ours_ms:.3f} ms).")
    if peer is not None and peer.iters:
        n = len(peer.iters)
        exits = {}
        for (status, ok), k in peer.exits.items():
            tot, val = exits.get(status, (0, 0))
            exits[status] = (tot + k, val + (k if ok else 0))
        text += (f"\nIPOPT over all {n} starts: " + ", ".join(
            f"{st} {100 * tot / n:.1f} % (valid {val})" for st, (tot, val) in
            sorted(exits.items(), key=lambda e: -e[1][0])) +
                 f"; median {np.median(peer.iters):.0f} iterations per start, "
                 f"{peer.wall * 1e3 / max(sum(peer.iters), 1):.3f} ms per iteration on average.")
    per_p = []
    for p in range(2, 9):
        d = [methods["ours (closed form)"][k][1] * 1e3 for k, i in enumerate(suite) if i.p == p]
        per_p.append(f"p={p}: {np.median(d):.3f}")
    text += "\nOurs, median ms by p: " + ", ".join(per_p) + "."
    return text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--single", type=int, default=200)
    ap.add_argument("--rendezvous", type=int, default=100)
    ap.add_argument("--ref-starts", type=int, default=20)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--write", metavar="FILE", help="also write the table into this Markdown file")
    args = ap.parse_args()
    t0 = time.time()
    text = run(args)
    header = (f"## Planner (issue: foundation)\n\nCommand: `.venv/bin/python bench/bench_planner.py "
              f"--single {args.single} --rendezvous {args.rendezvous} --ref-starts {args.ref_starts} "
              f"--seed {args.seed}`\nMachine: {platform.processor() or platform.machine()}, "
              f"Python {platform.python_version()}, 2 cores; wall time {time.time() - t0:.0f} s.\n")
    print(header + text)
    if args.write:
        write_section(args.write, header + text + NOTES, BEGIN, END)


NOTES = """
Reading the table: every method solves the same time-scaled NLP (θ ≥ 0, 2p arcs, first
direction +1); "best T" is the smallest T any method found on that instance, and a method
reaches it when its T is within 1e-6.  Starts for SLSQP and IPOPT are uniform in [0, π]^2p.
IPOPT (one nlpsol per kind and p, built and run once before the timing, then called with new x0
and parameters; exact AD derivatives; bound_relax_factor 0, tol 1e-8, print_level 0): a start
counts when its point is finite, 0 ≤ θ ≤ 2π within 1e-9 and its terminal residual is below 1e-8,
whatever the exit status.  The issue's orientation for CasADi/IPOPT (about 4 ms and two thirds
from one start, 40 ms and 98 % from ten) is for its own suite; this suite has p = 2..8, goals up
to ±2.5p, rendezvous pairs up to ±2p apart and starts U[0, π]^2p, and IPOPT runs with MUMPS
(HSL's ma27 needs libhsl.so, which is not installed), at the cost per iteration printed above.
Our closed form is global by construction (see
`microdubins_ros/min_time_exact.py`); the table checks that claim against every other method.
"""

BEGIN, END = "<!-- planner:begin -->", "<!-- planner:end -->"


if __name__ == "__main__":
    main()
