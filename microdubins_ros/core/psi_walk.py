"""Schedules as walks on the ψ-line: the structure behind planning for several robots at once.

With one shared field sign s(t) ∈ {+1, −1, 0}, let ψ(t) = ∫ s dt [s].  Every robot turns with
α_i = α_i0 + ω_i ψ (ω_i = (q/m)_i |B|), and traversing a ψ-interval [a, b] in either direction
moves robot i by the same vector R_i (F(α_i0 + ω_i b) − F(α_i0 + ω_i a)), F(α) = (−cos α, −sin α).
So a schedule is a walk on the ψ-line from 0 (its turning points), the robots' displacements
are linear in how often each piece of the line is walked, and T is the length walked.
"""
from __future__ import annotations

import numpy as np

from .schedule import Schedule
from .units import FloatArray


def F(alpha: FloatArray) -> FloatArray:
    """(…, 2): the antiderivative of the unit velocity v(α) = (sin α, −cos α): F(α) = (−cos α, −sin α)."""
    alpha = np.asarray(alpha, dtype=float)
    return np.stack([-np.cos(alpha), -np.sin(alpha)], axis=-1)


def interval_displacement(states0: FloatArray, radius: FloatArray, omega: FloatArray,
                          a: float, b: float) -> FloatArray:
    """(N, 2): how far each robot moves when ψ goes from ``a`` to ``b`` (or back: the same)."""
    s = np.atleast_2d(np.asarray(states0, dtype=float))
    r = np.asarray(radius, dtype=float)[:, None]
    w = np.asarray(omega, dtype=float)
    lo, hi = min(a, b), max(a, b)
    moved: FloatArray = r * (F(s[:, 2] + w * hi) - F(s[:, 2] + w * lo))
    return moved


def walk_displacement(states0: FloatArray, radius: FloatArray, omega: FloatArray,
                      turns: FloatArray) -> FloatArray:
    """(N, 2): displacement after walking ψ through ``turns`` (ψ_0 = 0, ψ_1, …, ψ_K)."""
    psi = np.asarray(turns, dtype=float)
    total: FloatArray = sum((interval_displacement(states0, radius, omega, a, b)
                             for a, b in zip(psi[:-1], psi[1:], strict=True)),
                            np.zeros((np.atleast_2d(states0).shape[0], 2)))
    return total


def schedule_from_turns(turns: FloatArray) -> Schedule:
    """The schedule [s] of a walk through ``turns`` (ψ_0 = 0 first): |Δψ| with direction sign(Δψ)."""
    steps = np.diff(np.asarray(turns, dtype=float))
    return Schedule(np.abs(steps), np.sign(steps)).compressed()


def schedule_turns(schedule: Schedule) -> FloatArray:
    """The walk of a schedule [s]: ψ at every segment end, from ψ_0 = 0 (field-off segments add nothing)."""
    return np.concatenate([[0.0], np.cumsum(schedule.durations * schedule.signs)])
