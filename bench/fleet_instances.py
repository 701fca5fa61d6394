"""Seeded fleet instances (issue 20): N robots, their q/m spacing, starts in a box, targets 1–3 m away.

    .venv/bin/python bench/fleet_instances.py issue20-even50 --yaml even50.yaml   # a problem file
    .venv/bin/microdubins fleet even50.yaml --time-limit 60

An instance is a ``Spec`` and a seed: the same pair gives the same ``Problem`` on every machine
(numpy's ``default_rng`` streams are stable).  Starts are uniform in [0, box]² with uniform
heading; each target lies at a uniform distance in ``reach`` from its start, in a uniform
direction; R = ``radius`` for every robot; |B| = ``field`` (so ω = q/m · |B|).  The q/m spacing:

* ``even``: evenly spaced over ``qm`` (both ends included), shuffled among the robots;
* ``random``: uniform over ``qm``;
* ``clustered``: ``clusters`` centres evenly over ``qm``, each robot at a centre plus
  U[−½, ½] · ``cluster_width`` · (hi − lo) (robots of one cluster nearly copies of each other);
* ``pair``: ``random``, then robot 1 gets robot 0's q/m plus ``pair_gap`` (a near-identical pair:
  the issue's 1.2e-4 rad/s at |B| = 1).

``NAMED`` holds the issue's instances; ``bench_fleet.py`` draws its n50, n100 and pair50 suites here.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, replace

import numpy as np

from microdubins_ros.core.planning import Problem

SPACINGS = ("even", "random", "clustered", "pair")


@dataclass(frozen=True)
class Spec:
    """How to draw one fleet instance (see the module docstring)."""

    n: int
    spacing: str = "even"
    box: float = 16.0
    reach: tuple[float, float] = (1.0, 3.0)
    qm: tuple[float, float] = (0.5, 1.5)
    radius: float = 1.0
    field: float = 1.0
    clusters: int = 5
    cluster_width: float = 0.01
    pair_gap: float = 1.2e-4

    def __post_init__(self) -> None:
        if self.spacing not in SPACINGS:
            raise ValueError(f"spacing must be one of {', '.join(SPACINGS)}, got {self.spacing!r}")
        if self.n < (2 if self.spacing == "pair" else 1):
            raise ValueError(f"n must be >= {2 if self.spacing == 'pair' else 1}, got {self.n}")
        if not (0 < self.qm[0] <= self.qm[1]) or not (0 <= self.reach[0] <= self.reach[1]):
            raise ValueError("qm must be 0 < lo <= hi and reach 0 <= lo <= hi")


def charge_to_mass(spec: Spec, rng: np.random.Generator) -> np.ndarray:
    """The n q/m values of ``spec``'s spacing [C/kg]."""
    lo, hi = spec.qm
    n = spec.n
    if spec.spacing == "even":
        return rng.permutation(np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)]))
    if spec.spacing == "clustered":
        centres = np.linspace(lo, hi, spec.clusters) if spec.clusters > 1 else np.array([0.5 * (lo + hi)])
        qm = centres[rng.integers(0, centres.size, n)] + rng.uniform(-0.5, 0.5, n) * spec.cluster_width * (hi - lo)
        return np.asarray(np.clip(qm, lo, hi))
    qm = rng.uniform(lo, hi, n)
    if spec.spacing == "pair":
        qm[1] = qm[0] + spec.pair_gap / spec.field
    return qm


def make(spec: Spec, seed: int | list[int]) -> Problem:
    """The instance ``spec`` draws from ``default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    n = spec.n
    xy = rng.uniform(0.0, spec.box, (n, 2))
    heading = rng.uniform(-math.pi, math.pi, n)
    dist = rng.uniform(spec.reach[0], spec.reach[1], n)
    bearing = rng.uniform(-math.pi, math.pi, n)
    goals = xy + dist[:, None] * np.c_[np.cos(bearing), np.sin(bearing)]
    qm = charge_to_mass(spec, rng)
    return Problem("fleet", np.c_[xy, heading], np.full(n, spec.radius), qm, spec.field, goals)


#: The issue's instances, by name: (spec, seed).
NAMED: dict[str, tuple[Spec, int]] = {
    "issue20-even50": (Spec(50, "even"), 20),      # q/m evenly over [0.5, 1.5], R = 1, 16 m box, 1–3 m
    "issue20-pair50": (Spec(50, "pair"), 20),      # q/m random, robots 1 and 2 1.2e-4 rad/s apart
    "issue20-even100": (Spec(100, "even"), 20),
    "issue20-clustered50": (Spec(50, "clustered"), 20),
}


def named(name: str) -> Problem:
    """One of ``NAMED``."""
    if name not in NAMED:
        raise KeyError(f"unknown instance {name!r} (one of {', '.join(NAMED)})")
    spec, seed = NAMED[name]
    return make(spec, seed)


def problem_yaml(problem: Problem) -> str:
    """The problem as a ``microdubins fleet`` file (alpha = paper angle)."""
    assert problem.goals is not None
    lines = [f"field_magnitude: {problem.field_magnitude!r}", "robots:"]
    for i in range(problem.n):
        x, y, a = (float(v) for v in problem.starts[i])
        gx, gy = (float(v) for v in problem.goals[i])
        lines.append(f"  - {{name: r{i + 1}, x: {x!r}, y: {y!r}, alpha: {a!r}, radius: {float(problem.radius[i])!r}, "
                     f"charge_to_mass: {float(problem.charge_to_mass[i])!r}, target: [{gx!r}, {gy!r}]}}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("name", nargs="?", help=f"a named instance ({', '.join(NAMED)}); else --n and --spacing")
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--spacing", choices=SPACINGS, default="even")
    ap.add_argument("--seed", type=int, default=20)
    ap.add_argument("--yaml", metavar="FILE", help="write the problem file here (default: stdout)")
    args = ap.parse_args(argv)
    try:
        problem = named(args.name) if args.name else make(replace(Spec(args.n), spacing=args.spacing), args.seed)
    except (KeyError, ValueError) as e:
        ap.exit(2, f"{ap.prog}: error: {e.args[0]}\n")
    text = problem_yaml(problem)
    if args.yaml:
        with open(args.yaml, "w", encoding="utf-8") as f:
            f.write(text)
    else:
        print(text, end="")


if __name__ == "__main__":
    main()
