"""Several robots, each to its own target, under one field: a schedule and a certified bound.

The bound is ``fleet_bound``'s branch and bound over walk ranges (LP relaxation, weak duality).
The schedule comes from the lowest-bound cells: their LP masses become a walk (to one end, then
to the other with one back-and-forth per mass), which the time-scaled NLP (SLSQP with the
closed-form Jacobian of ``time_scaling``) polishes to exact terminal constraints.  The result
is a local optimum; ``lower_bound`` and ``gap`` say how far from the optimum it can be at most.
"""
from __future__ import annotations

import math
import time

import numpy as np

from ..schedule import Schedule
from ..time_scaling import end_points_and_jacobian, multistart
from .fleet_bound import Cell, Robots, branch_and_bound
from .problem import Options, Problem
from .result import PlanResult, failed, finished

METHOD = "lp"
#: Relative turn-rate spacing below which robots count as turning at the same rate.
SAME_RATE = 1e-9


def supports(problem: Problem) -> str | None:
    """None if this planner applies, else why not."""
    return None if problem.goals is not None and problem.n >= 1 else "a target for every robot"


def check_rates(problem: Problem) -> None:
    """ValueError when robots that turn at one rate are asked for inconsistent displacements.

    Robots with one ω move as rotated and scaled copies: robot j's displacement is
    R_j e^{iα_j} W for one common W, so targets must agree on W.
    """
    omega = problem.omega
    need = (problem.goals - problem.starts[:, :2]) @ np.array([1.0, 1j])
    m = problem.radius * np.exp(1j * problem.starts[:, 2])
    for i in range(problem.n):
        for j in range(i + 1, problem.n):
            if abs(omega[i] - omega[j]) <= SAME_RATE * omega[i]:
                wi, wj = need[i] / m[i], need[j] / m[j]
                if abs(wi - wj) > 1e-7 * max(1.0, abs(wi)):
                    raise ValueError(f"robots {i + 1} and {j + 1} turn at the same rate, so they move as "
                                     "rotated copies of each other; their targets ask for different motions")


def walk_from(cell: Cell, omega_max: float, tiny: float = 1e-9, max_turn: float = 0.5) -> tuple[np.ndarray, int]:
    """(θ [s], first sign) of the walk of a cell: to its first end, then to the other, with
    back-and-forths centred on each LP mass point (mass μ: extra traversals of total length μ,
    split into zig-zags that turn each robot by at most ``max_turn`` rad, which is how a walk
    approximates a straight run)."""
    psi, mu = cell.masses
    keep = mu > tiny
    points = sorted(zip(psi[keep], mu[keep]), reverse=not cell.a_first)
    first, last = (cell.a2, cell.b1) if cell.a_first else (cell.b1, cell.a2)
    way = 1.0 if cell.a_first else -1.0  # direction of the final pass
    turns = [0.0, first]
    for x, m in points:
        pieces = max(1, int(math.ceil(0.5 * m * omega_max / max_turn)))
        half = 0.25 * m / pieces  # each piece walks [x − half, x + half] twice more: 4·half
        for _ in range(pieces):
            turns += [x + way * half, x - way * half]
    turns.append(last)
    steps = np.diff(turns)
    signs, theta = [], []
    for d, t in zip(np.sign(steps), np.abs(steps)):
        if d == 0:
            continue
        if signs and d == signs[-1]:
            theta[-1] += t  # same direction: one longer arc
            continue
        signs.append(d)
        theta.append(t)
    return np.array(theta), int(signs[0]) if signs else 1


def polish(problem: Problem, theta0: np.ndarray, first: int, seeds: int, rng: np.random.Generator):
    """SLSQP on the time-scaled NLP from the walk (and jittered copies): the best feasible θ."""
    n = theta0.size
    signs = first * (1.0 - 2.0 * (np.arange(n) % 2))
    goals = problem.goals

    def constraint(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        end, jac = end_points_and_jacobian(theta, signs, problem.starts, problem.radius, problem.omega)
        return (end - goals).reshape(-1), jac.reshape(-1, n)
    upper = float(theta0.max()) * 2.0 + 2 * math.pi / float(problem.omega.min())
    starts = [theta0] + [np.clip(theta0 * rng.uniform(0.8, 1.2, n), 0, upper) for _ in range(seeds)]
    return multistart(constraint, n, starts, upper, feasibility_tol=1e-10 * max(1.0, float(problem.radius.min()))), signs


def plan(problem: Problem, options: Options) -> PlanResult:
    """Schedule every robot to its target; certified lower bound and gap within the time limit."""
    t0 = time.perf_counter()
    reason = supports(problem)
    if reason:
        raise ValueError(reason)
    check_rates(problem)
    robots = Robots(problem.starts, problem.radius, problem.omega, problem.goals - problem.starts[:, :2])
    rng = np.random.default_rng(options.seed)
    limit = float(options.time_limit)

    def left() -> float:
        return limit - (time.perf_counter() - t0)

    def improve(cells: list[Cell], best: tuple | None, keep: float, top: int = 3) -> tuple | None:
        """Walks of the ``top`` cells, polished while ``keep`` s of the budget remain (always
        until one is feasible); the best feasible (T, θ, signs) so far."""
        for cell in cells[:top]:
            for max_turn in (0.5, math.inf):  # straight runs as fine zig-zags, or one per mass
                theta0, first = walk_from(cell, float(problem.omega.max()), max_turn=max_turn)
                if theta0.size == 0 or (best is not None and left() < keep):
                    continue
                out, signs = polish(problem, theta0, first, 1, rng)
                if out.success and (best is None or out.T < best[0] - 1e-9):
                    best = (out.T, out.theta, signs)
        return best

    scale = 8 * math.pi / float(problem.omega.min())
    best, explored, lower, complete = None, 0, math.nan, False
    while best is None and scale < 1e6 and left() > 0:
        search = branch_and_bound(robots, scale, 0.05 * limit)
        explored += search.cells
        best = improve(search.best, best, 0.5 * limit)  # half the budget is the certificate's
        scale *= 2.0
    if best is None:
        return failed(problem, METHOD, 0, f"no schedule found within {limit:g} s", math.nan, t0, bound_kind="lp")
    while left() > 0 and not complete:
        # every walk shorter than the incumbent lies in an open cell: the bound, and new walks
        bound = branch_and_bound(robots, best[0], max(0.05, 0.5 * left()))
        explored += bound.cells
        lower = bound.lower if math.isnan(lower) else max(lower, bound.lower)
        complete = bound.complete
        previous = best[0]
        best = improve(bound.best, best, 0.0)
        if best[0] < previous - 1e-9:
            complete = False  # a shorter walk: certify again against it
    T, theta, signs = best
    schedule = Schedule(theta, signs).compressed()
    note = "" if complete else " (bound not converged within the time limit)" if not math.isnan(lower) \
        else " (no time left to certify a bound)"
    return finished(problem, METHOD, schedule, theta * float(problem.omega[0]), int(signs[0]),
                    int(math.ceil(len(schedule) / 2)), f"LP-seeded SLSQP; certified bound from {explored} "
                    f"range cells{note}", lower, t0, bound_kind="lp")
