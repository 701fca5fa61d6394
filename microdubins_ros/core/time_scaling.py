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
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
from scipy.optimize import minimize

from .propagation import arc
from .units import TWO_PI



def end_points_and_jacobian(theta: np.ndarray, signs: np.ndarray, states0: np.ndarray,
                            radius: np.ndarray, omega: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End positions (N, 2) of N robots and their Jacobian (N, 2, n) w.r.t. the n durations.

    ``omega`` is each robot's turn rate |u| = (q/m)|B| (1 in the paper's scaled form).
    """
    s = np.asarray(states0, dtype=float).reshape(-1, 3).copy()
    radius = np.broadcast_to(np.asarray(radius, dtype=float), (s.shape[0],))
    omega = np.broadcast_to(np.asarray(omega, dtype=float), (s.shape[0],))
    n = len(theta)
    centres = np.empty((n, s.shape[0], 2))
    for i in range(n):
        centres[i, :, 0] = s[:, 0] + signs[i] * radius * np.cos(s[:, 2])
        centres[i, :, 1] = s[:, 1] + signs[i] * radius * np.sin(s[:, 2])
        s = arc(s, radius, signs[i] * omega * theta[i])
    end = s[:, :2]
    rel = end[None, :, :] - centres                                  # (n, N, 2)
    jac = np.empty((s.shape[0], 2, n))
    scale = (omega[None, :] * np.asarray(signs, dtype=float)[:, None])  # (n, N)
    jac[:, 0, :] = (-scale * rel[:, :, 1]).T
    jac[:, 1, :] = (scale * rel[:, :, 0]).T
    return end, jac


@dataclass
class SqpOutcome:
    """Best SLSQP solution found: durations, cost, terminal residual, iterations, status."""

    theta: np.ndarray
    T: float
    residual: float
    nit: int
    success: bool
    message: str
    starts: int


def solve_sqp(constraint: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], n: int,
              x0: np.ndarray, upper: float, tol: float = 1e-10,
              maxiter: int = 200) -> tuple[np.ndarray, int, str]:
    """One SLSQP run of min Σθ s.t. constraint(θ) = 0, 0 ≤ θ ≤ upper; returns (θ, nit, msg)."""
    cache: dict[str, np.ndarray] = {}

    def value_jac(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        key = x.tobytes()
        if cache.get("key") != key:
            cache["key"] = key
            cache["val"], cache["jac"] = constraint(x)
        return cache["val"], cache["jac"]

    ones = np.ones(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        res = minimize(lambda x: float(x.sum()), np.clip(x0, 0.0, upper), jac=lambda x: ones,
                       method="SLSQP", bounds=[(0.0, upper)] * n,
                       constraints=[{"type": "eq", "fun": lambda x: value_jac(x)[0],
                                     "jac": lambda x: value_jac(x)[1]}],
                       options={"ftol": tol, "maxiter": maxiter})
    return np.asarray(res.x, dtype=float), int(res.nit), str(res.message)


def multistart(constraint: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], n: int,
               seeds: Sequence[np.ndarray], upper: float, feasibility_tol: float = 1e-8,
               ) -> SqpOutcome:
    """SLSQP from every seed; the best start whose result is finite and feasible wins.

    ``success`` alone is not trusted (scipy can report success with NaN or infeasible points):
    a result counts only if it is finite, within bounds and meets the constraints.
    """
    best: SqpOutcome | None = None
    total_nit = 0
    for x0 in seeds:
        x, nit, msg = solve_sqp(constraint, n, np.asarray(x0, dtype=float), upper)
        total_nit += nit
        if not np.all(np.isfinite(x)):
            continue
        x = np.clip(x, 0.0, upper)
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


def random_seeds(n: int, count: int, rng: np.random.Generator, upper: float = TWO_PI) -> list[np.ndarray]:
    """``count`` uniformly random duration vectors in [0, upper]^n."""
    return [rng.uniform(0.0, upper, n) for _ in range(count)]


def single_robot_constraint(x0: float, y0: float, alpha0: float, gx: float, gy: float,
                            signs: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Terminal constraint P(T) − G of one unit robot (scaled form, eq. 10) and its Jacobian."""
    start = np.array([[x0, y0, alpha0]])
    goal = np.array([gx, gy])

    def c(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        end, jac = end_points_and_jacobian(theta, signs, start, 1.0, 1.0)
        return end[0] - goal, jac[0]
    return c


def meeting_constraint(states0: np.ndarray, radius: np.ndarray, omega: np.ndarray,
                       signs: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Constraint P_j(T) − P_1(T) = 0 for j ≥ 2 (eq. 18 for N robots) and its Jacobian."""
    def c(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        end, jac = end_points_and_jacobian(theta, signs, states0, radius, omega)
        return (end[1:] - end[0]).reshape(-1), (jac[1:] - jac[0]).reshape(-1, len(theta))
    return c
