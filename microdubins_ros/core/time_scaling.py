"""The paper's numerical method (IV-A, IV-B): time-scaling transformation plus SQP.

After the time-scaling transformation (eqs. 15-17) the decision variables are the arc
durations θ_1..θ_2p ≥ 0 with fixed alternating directions, the cost is T = Σθ_i and the
constraints are the terminal conditions.  The end point is a closed-form function of θ, and so
is its Jacobian: lengthening arc i by dθ rotates the rest of the path about that arc's centre
C_i by ω s_i dθ, hence ∂P(T)/∂θ_i = ω s_i J (P(T) − C_i) with J the 90° rotation.  scipy's
SLSQP solves the NLP; ``multistart`` runs it from several starts and keeps the best.
"""
from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .units import TWO_PI, FloatArray


def _running(start: FloatArray, steps: FloatArray) -> FloatArray:
    """start, start + steps[0], ... (axis 0, one row more than ``steps``), summed in propagation's order."""
    return np.cumsum(np.concatenate([start[None], steps]), axis=0)


def arc_geometry(theta: FloatArray, signs: FloatArray, states0: FloatArray, radius: FloatArray | float,
                 omega: FloatArray | float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Every arc of N robots at once (cumulative sums of the chord form of ``propagation.arc``):
    (Δα (n, N), α at each arc's start (n, N), positions at every arc boundary (n + 1, N, 2),
    each arc's centre (n, N, 2))."""
    s0 = np.asarray(states0, dtype=float).reshape(-1, 3)
    nr = s0.shape[0]
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (nr,))
    omega = np.broadcast_to(np.asarray(omega, dtype=float), (nr,))
    sg = np.asarray(signs, dtype=float).reshape(-1)
    dal = (sg * np.asarray(theta, dtype=float).reshape(-1))[:, None] * omega[None, :]   # (n, N)
    a_start = _running(s0[:, 2], dal)[:-1]                                              # α at each arc's start
    chord = 2.0 * radius[None, :] * np.sin(0.5 * np.abs(dal))
    mid = a_start + 0.5 * dal
    disp = np.stack([chord * np.sin(mid), -chord * np.cos(mid)], axis=-1)              # (n, N, 2)
    p_all = _running(s0[:, :2], disp)
    sr = sg[:, None] * radius[None, :]
    centres = p_all[:-1] + np.stack([sr * np.cos(a_start), sr * np.sin(a_start)], axis=-1)
    return dal, a_start, p_all, centres


def end_points_and_jacobian(theta: FloatArray, signs: FloatArray, states0: FloatArray,
                            radius: FloatArray | float, omega: FloatArray | float) -> tuple[FloatArray, FloatArray]:
    """End positions (N, 2) of N robots and their Jacobian (N, 2, n) w.r.t. the n durations.

    ``omega`` is each robot's turn rate |u| = (q/m)|B| (1 in the paper's scaled form).  All arcs
    at once (``arc_geometry``): no loop over arcs.
    """
    sg = np.asarray(signs, dtype=float).reshape(-1)
    _, _, p_all, centres = arc_geometry(theta, sg, states0, radius, omega)
    end = p_all[-1]
    nr = end.shape[0]
    omega = np.broadcast_to(np.asarray(omega, dtype=float), (nr,))
    rel = end[None, :, :] - centres                                  # (n, N, 2)
    jac = np.empty((nr, 2, sg.size))
    scale = omega[None, :] * sg[:, None]                             # (n, N)
    jac[:, 0, :] = (-scale * rel[:, :, 1]).T
    jac[:, 1, :] = (scale * rel[:, :, 0]).T
    return end, jac


@dataclass
class SqpOutcome:
    """Best SLSQP solution found: durations, cost, terminal residual, iterations, status."""

    theta: FloatArray
    T: float
    residual: float
    nit: int
    success: bool
    message: str
    starts: int


def solve_sqp(constraint: Callable[[FloatArray], tuple[FloatArray, FloatArray]], n: int,
              x0: FloatArray, upper: float, tol: float = 1e-10,
              maxiter: int = 200, lower: float = 0.0) -> tuple[FloatArray, int, str]:
    """One SLSQP run of min Σθ s.t. constraint(θ) = 0, lower ≤ θ ≤ upper; returns (θ, nit, msg).

    ``lower`` > 0 is a minimum dwell: every arc lasts at least that long."""
    cache: dict[bytes, tuple[FloatArray, FloatArray]] = {}  # the last x (its bytes): (value, Jacobian)

    def value_jac(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = constraint(x)
        return cache[key]

    if value_jac(np.clip(x0, lower, upper))[0].size > n:
        # the durations are then isolated points (nothing to minimise), and scipy 1.17's SLSQP
        # corrupts its heap with more equality constraints than variables ("double free" aborts)
        return newton_polish(value_jac, np.clip(x0, lower, upper), lower, upper, steps=50), 0, \
            "more constraints than durations: Gauss-Newton least squares (no SLSQP)"
    ones = np.ones(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # scipy-stubs type a constraint dict's "fun" as scalar-valued; SLSQP takes vector equalities
        res = minimize(lambda x: float(x.sum()), np.clip(x0, lower, upper), jac=lambda x: ones,  # type: ignore[call-overload]
                       method="SLSQP", bounds=[(lower, upper)] * n,
                       constraints=[{"type": "eq", "fun": lambda x: value_jac(x)[0],
                                     "jac": lambda x: value_jac(x)[1]}],
                       options={"ftol": tol, "maxiter": maxiter})
    return np.asarray(res.x, dtype=float), int(res.nit), str(res.message)


def multistart(constraint: Callable[[FloatArray], tuple[FloatArray, FloatArray]], n: int,
               seeds: Sequence[FloatArray], upper: float, feasibility_tol: float = 1e-8,
               lower: float = 0.0, polish: bool = False) -> SqpOutcome:
    """SLSQP from every seed; the best start whose result is finite and feasible wins.

    ``success`` alone is not trusted (scipy can report success with NaN or infeasible points):
    a result counts only if it is finite, within bounds and meets the constraints.  Every θ_i
    is kept in [lower, upper]; ``polish`` adds Newton steps on the constraint (``newton_polish``).
    """
    best: SqpOutcome | None = None
    total_nit = 0
    for x0 in seeds:
        x, nit, msg = solve_sqp(constraint, n, np.asarray(x0, dtype=float), upper, lower=lower)
        total_nit += nit
        if not np.all(np.isfinite(x)):
            continue
        x = np.clip(x, lower, upper)
        if polish:
            x = newton_polish(constraint, x, lower, upper)
        res = float(np.max(np.abs(constraint(x)[0])))
        ok = res <= feasibility_tol
        T = float(x.sum())
        if best is None or (ok and (not best.success or T < best.T)) or \
                (not ok and not best.success and res < best.residual):
            best = SqpOutcome(x, T, res, 0, ok, msg, 0)
    if best is None:
        return SqpOutcome(np.full(n, np.nan), math.nan, math.inf, total_nit, False,
                          "SLSQP returned no finite point", len(seeds))
    best.nit, best.starts = total_nit, len(seeds)
    if not best.success:
        best.message = f"no feasible point from {len(seeds)} starts (best residual {best.residual:.3g})"
    return best


def newton_polish(constraint: Callable[[FloatArray], tuple[FloatArray, FloatArray]], x: FloatArray,
                  lower: float, upper: float, steps: int = 4) -> FloatArray:
    """Minimum-norm Newton steps on constraint(θ) = 0 over the θ_i strictly inside [lower, upper]
    (bounds kept), each kept only if it lowers the residual: SLSQP's 1e-9 becomes ~1e-15."""
    best, res = x, float(np.max(np.abs(constraint(x)[0])))
    for _ in range(steps):
        c, jac = constraint(best)
        free = (best > lower) & (best < upper)
        if res == 0.0 or not free.any():
            break
        step = np.zeros_like(best)
        step[free] = -np.linalg.lstsq(jac[:, free], c, rcond=None)[0]
        trial = np.clip(best + step, lower, upper)
        r = float(np.max(np.abs(constraint(trial)[0])))
        if not r < res:
            break
        best, res = trial, r
    return best


def newton_roots(constraint: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
                 seeds: Sequence[FloatArray], lower: float, upper: float, period: float | None = None,
                 steps: int = 30, feasibility_tol: float = 1e-8) -> SqpOutcome:
    """Gauss–Newton from every seed on constraint(θ) = 0 with θ in [lower, upper]; the shortest
    feasible root wins.  For as many θ as equations (or fewer), where the feasible points are
    isolated and SLSQP mostly runs out of iterations.  With ``period`` (one robot: a whole turn
    changes nothing) θ is wrapped into [lower, lower + period) instead of clipped."""
    def keep(x: FloatArray) -> FloatArray:
        return lower + np.mod(x - lower, period) if period else np.clip(x, lower, upper)
    best: SqpOutcome | None = None
    for x0 in seeds:
        x = keep(np.asarray(x0, dtype=float))
        for _ in range(steps):
            c, jac = constraint(x)
            if not np.all(np.isfinite(c)) or float(np.max(np.abs(c))) <= 1e-15:
                break
            x = keep(x - np.linalg.lstsq(jac, c, rcond=None)[0])
        res = float(np.max(np.abs(constraint(x)[0])))
        if res <= feasibility_tol and (best is None or x.sum() < best.T):
            best = SqpOutcome(x, float(x.sum()), res, steps, True, "Newton root", len(seeds))
    n = len(seeds[0]) if len(seeds) else 0
    return best or SqpOutcome(np.full(n, np.nan), math.nan, math.inf, 0, False, f"no root from {len(seeds)} starts",
                              len(seeds))


def random_seeds(n: int, count: int, rng: np.random.Generator, upper: float = TWO_PI,
                 lower: float = 0.0) -> list[FloatArray]:
    """``count`` uniformly random duration vectors in [lower, upper]^n."""
    return [rng.uniform(lower, upper, n) for _ in range(count)]


def single_robot_constraint(x0: float, y0: float, alpha0: float, gx: float, gy: float,
                            signs: FloatArray) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    """Terminal constraint P(T) − G of one unit robot (scaled form, eq. 10) and its Jacobian.

    The arithmetic of ``end_points_and_jacobian`` for one robot, arc by arc in scalars: SLSQP
    calls this some 100 times per start, and numpy's per-call overhead on arrays of a few arcs
    made it 5-11× slower, the same numbers (``bench/bench_time_scaling.py``)."""
    sg = [float(v) for v in np.asarray(signs, dtype=float).reshape(-1)]
    n = len(sg)
    sin, cos = math.sin, math.cos

    def c(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        th = np.asarray(theta, dtype=float).reshape(-1).tolist()
        x, y, a = x0, y0, alpha0
        centres = []
        for s, t in zip(sg, th, strict=True):
            centres.append((x + s * cos(a), y + s * sin(a)))   # the arc's centre (R = 1, ω = 1)
            d = s * t
            chord = 2.0 * sin(0.5 * abs(d))
            mid = a + 0.5 * d
            x += chord * sin(mid)
            y += -chord * cos(mid)
            a += d
        jac = np.empty((2, n))
        jac[0] = [-s * (y - cy) for s, (_, cy) in zip(sg, centres, strict=True)]
        jac[1] = [s * (x - cx) for s, (cx, _) in zip(sg, centres, strict=True)]
        return np.array([x - gx, y - gy]), jac
    return c


def meeting_constraint(states0: FloatArray, radius: FloatArray, omega: FloatArray,
                       signs: FloatArray) -> Callable[[FloatArray], tuple[FloatArray, FloatArray]]:
    """Constraint P_j(T) − P_1(T) = 0 for j ≥ 2 (eq. 18 for N robots) and its Jacobian."""
    def c(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        end, jac = end_points_and_jacobian(theta, signs, states0, radius, omega)
        return (end[1:] - end[0]).reshape(-1), (jac[1:] - jac[0]).reshape(-1, len(theta))
    return c
