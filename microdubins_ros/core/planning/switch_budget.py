"""Choosing the switch budget p: a fixed p, or "auto" (smallest p that reaches, raised while
T improves by more than ``p_tol``), the same rule for every planner."""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..units import FloatArray
from .problem import Options


@dataclass(frozen=True)
class Attempt:
    """One solve at a fixed p: θ padded to 2p (scaled time), first direction, T (nan = none found)."""

    theta: FloatArray
    first_sign: int
    T: float
    nit: int = 0
    message: str = ""

    @classmethod
    def none(cls, p: int, message: str) -> Attempt:
        return cls(np.full(2 * p, np.nan), 1, math.nan, 0, message)


class OutOfReach(Exception):
    """The target cannot be reached with the allowed p (``p`` is the budget that was tried)."""

    def __init__(self, p: int, message: str) -> None:
        super().__init__(message)
        self.p = p


def choose_p(solve_at: Callable[[int], Attempt], options: Options, need: int = 1,
             target: str = "goal") -> tuple[int, Attempt]:
    """(p, attempt) by ``options.p``; ``need`` is the smallest p that can reach (1 if unknown).

    Raises OutOfReach when ``need`` exceeds the budget.
    """
    if isinstance(options.p, str):  # "auto", the only string Options accepts
        if need > options.p_max:
            raise OutOfReach(options.p_max, f"{target} out of reach with p <= p_max = {options.p_max}; "
                                            f"the smallest p that reaches it is {need}")
        p, best = need, solve_at(need)
        for pp in range(need + 1, options.p_max + 1):
            nxt = solve_at(pp)
            if not math.isfinite(best.T):  # a local solver found nothing yet: keep raising p
                p, best = pp, nxt
                continue
            if not (best.T - nxt.T > options.p_tol * best.T):
                break
            p, best = pp, nxt
        return p, best
    if options.p < need:
        raise OutOfReach(options.p, f"{target} out of reach with p = {options.p} (at most "
                                    f"{2 * options.p - 1} switches); the smallest p that reaches it is {need}")
    return options.p, solve_at(options.p)
