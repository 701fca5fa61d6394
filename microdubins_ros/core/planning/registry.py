"""Every planner, by (problem kind, method): the one place a new planner is wired in.

A planner is a module with ``plan(problem, options) -> PlanResult`` and
``supports(problem) -> str | None`` (None, or why it does not apply).  Adding one is a new
module and one line in ``PLANNERS``; the planner node and the CLI dispatch through ``solve``.
"""
from __future__ import annotations

from types import ModuleType
from typing import Any

from . import arena_plan, fleet_plan, meeting_exact, meeting_sqp, point_exact, point_sqp
from .problem import Options, Problem
from .result import PlanResult

#: (kind, method) → planner module; for ``method="auto"`` the first that supports the problem wins,
#: those whose ``preferred(problem)`` is true tried first (the arena planner, when there is an arena).
PLANNERS: dict[tuple[str, str], ModuleType] = {
    ("goal", "exact"): point_exact,
    ("goal", "sqp"): point_sqp,
    ("rendezvous", "exact"): meeting_exact,
    ("rendezvous", "sqp"): meeting_sqp,
    ("fleet", "lp"): fleet_plan,
    ("goal", "arena"): arena_plan,
    ("fleet", "arena"): arena_plan,
}


def methods(kind: str) -> list[str]:
    """The registered methods of a problem kind, in preference order."""
    return [m for k, m in PLANNERS if k == kind]


def planner_for(problem: Problem, method: str = "auto") -> ModuleType:
    """The planner module for ``problem``; ValueError naming the choices if there is none."""
    if method != "auto":
        try:
            module = PLANNERS[(problem.kind, method)]
        except KeyError:
            raise ValueError(f"method must be one of auto, {', '.join(methods(problem.kind))} for a "
                             f"{problem.kind} problem, got {method!r}") from None
        reason = module.supports(problem)
        if reason:
            raise ValueError(f"method {method!r} does not apply to this {problem.kind} problem: {reason}")
        return module
    reasons = []
    order = sorted(methods(problem.kind), key=lambda m: not _preferred(PLANNERS[(problem.kind, m)], problem))
    for m in order:
        reason = PLANNERS[(problem.kind, m)].supports(problem)
        if reason is None:
            return PLANNERS[(problem.kind, m)]
        reasons.append(f"{m}: {reason}")
    raise ValueError(f"no planner for this {problem.kind} problem ({'; '.join(reasons)})")


def _preferred(module: ModuleType, problem: Problem) -> bool:
    """Whether ``module`` asks to be tried first for ``problem`` under ``method="auto"``."""
    prefers = getattr(module, "preferred", None)
    return bool(prefers(problem)) if prefers is not None else False


def solve(problem: Problem, method: str = "auto", options: Options | None = None, **kwargs: Any) -> PlanResult:
    """Plan ``problem`` with ``method`` ("auto": the first registered planner that applies).

    ``options`` or keyword arguments of ``Options`` (p, p_max, p_tol, free_first, starts, seed).
    With ``free_first`` the result also says what the paper's fixed +1 start would take.
    Raises ValueError on bad input or problems no planner can meet.
    """
    options = options or Options(**kwargs)
    module = planner_for(problem, method)
    result: PlanResult = module.plan(problem, options)
    if options.free_first and result.success:
        fixed = module.plan(problem, Options(result.p, options.p_max, options.p_tol, False,
                                             options.starts, options.seed, options.time_limit))
        result.fixed_first_T = fixed.T if fixed.success else float("inf")
        result.solve_time += fixed.solve_time
        if result.T < result.fixed_first_T - 1e-9:
            result.message += (f"; a first direction of {result.first_sign:+d} beats the fixed +1 start "
                               f"({result.fixed_first_T:.6g} s) by {result.fixed_first_T - result.T:.6g} s")
    return result
