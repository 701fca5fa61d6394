"""Coil-lag compensation: command timing that makes a first-order lagged field trace the planned path.

The coil's field follows the command through a first-order lag, τ dB/dt = B_cmd − B (τ [s],
``coil_time_constant``).  Speed and turn rate both scale with |B|, so every robot's path depends
only on the ψ-walk ψ(t) = ∫ B dt [T s] (α_i = α_i0 + (q/m)_i ψ): a robot moving while ψ increases
turns counter-clockwise, while ψ decreases clockwise, and where ψ is constant it stands still.
The path is therefore fixed by the walk's *turning points* (the ψ where B changes sign) and its
end; how fast the walk is traversed does not matter.

With B(0) = 0, integrating the lag gives ψ_app(t) = ψ_cmd(t) − τ B(t) exactly.  Where the applied
field crosses zero (a turning point) ψ_app = ψ_cmd, and after the final switch-off ψ_app → ψ_cmd.
On a command segment of sign s starting with applied field x·B0 relative to s
(x = s B/B0), s B(t)/B0 = 1 − (1 − x) e^{−t/τ}.  Solving for the command durations that put every
turning point and the end exactly where the plan has them gives, in closed form
(docs/planners.md, "Coil-lag compensation"):

    D_k  = d_k + τ ln(1 + max(−x_k, 0))                    (planned d_k, applied x_k at its start)
    d'_k = D_k + τ ln(1 + r_k),  r_k = √(1 − (1 − x_k) e^{−D_k/τ}),  x_{k+1} = −r_k
    d'_n = D_n                                              (the last field-on segment, then off)

so the applied walk is the planned walk, exactly, for any sequence of ±1 segments of positive
length; only its timing differs, and the motion ends asymptotically after the switch-off (the
field decays as e^{−t/τ}: ``settle_time``).  ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .propagation import arc
from .schedule import Schedule
from .units import FloatArray


def without_pauses(schedule: Schedule) -> Schedule:
    """The schedule's field-on segments in order, equal neighbours merged (field-off pauses
    between them dropped: a pause moves no robot, so the path is the same)."""
    c = schedule.compressed()
    on = c.signs != 0
    return Schedule(c.durations[on], c.signs[on]).compressed()


def compensate(schedule: Schedule, field_magnitude: float, tau: float, applied_field: float = 0.0) -> Schedule:
    """The command schedule [s] (same directions, then field off) whose lagged field (time constant
    ``tau`` [s], applied field ``applied_field`` [T] when the first command is given) has exactly the
    turning points and end of ``schedule``'s ψ-walk.

    The plan must start from :func:`plan_start`'s state for the schedule's first direction.  Every
    returned duration is at least the planned one, except a first segment that continues the field
    already applied (then it is the planned one): a ``min_dwell`` the plan meets, the commands meet.
    ``tau`` = 0 returns the walk unchanged.
    """
    walk = without_pauses(schedule)
    if tau <= 0.0 or len(walk) == 0:
        return walk
    b0 = float(field_magnitude)
    d, s = walk.durations, walk.signs
    x = float(s[0]) * float(applied_field) / b0  # applied field relative to the segment's direction
    out = np.empty(d.size)
    for k in range(d.size):
        big_d = float(d[k]) + tau * math.log1p(max(-x, 0.0))
        if k == d.size - 1:
            out[k] = big_d
            break
        y = (1.0 - x) * math.exp(-big_d / tau)
        r = math.sqrt(max(0.0, 1.0 - y))
        out[k] = big_d + tau * math.log1p(r)
        x = -r
    return Schedule(out, s)


def plan_start(states: FloatArray, radius: FloatArray, charge_to_mass: FloatArray, applied_field: float,
               tau: float, first_sign: int, field_magnitude: float) -> FloatArray:
    """The states (N, 3) to plan from when the first command (direction ``first_sign``) is given
    with ``applied_field`` [T] still acting on robots at ``states``.

    Same direction (or no field): where the robots would coast to with the field off
    (ψ advances by τ B).  Opposite direction: the turning point, reached when the applied field
    crosses zero after the command (ψ advances by −s τ B0 (|x| − ln(1 + |x|)), x = s B/B0).
    """
    s = np.asarray(states, dtype=float)
    b = float(applied_field)
    if tau <= 0.0 or b == 0.0:
        unchanged: FloatArray = s.copy()
        return unchanged
    if first_sign == 0 or math.copysign(1.0, b) == first_sign:
        dpsi = tau * b
    else:
        ax = abs(b) / float(field_magnitude)
        dpsi = math.copysign(1.0, b) * float(field_magnitude) * tau * (ax - math.log1p(ax))
    return arc(s, radius, np.asarray(charge_to_mass, dtype=float) * dpsi)


def first_sign(schedule: Schedule) -> int:
    """The direction of the schedule's first field-on segment (0 if it has none)."""
    w = without_pauses(schedule)
    return int(w.signs[0]) if len(w) else 0


def lagged_pieces(applied_field: float, bz: float, dt: float, tau: float) -> tuple[list[float], float]:
    """A command ``bz`` [T] held for ``dt`` [s] from applied field ``applied_field``: the ψ [T s] of
    each monotone piece (split where the applied field crosses zero) and the applied field at the end."""
    b = float(applied_field)
    if tau <= 0.0:
        return ([bz * dt] if dt > 0 and bz != 0.0 else []), float(bz)
    if dt <= 0.0:
        return [], b

    def psi(t: float) -> float:  # ∫_0^t B: u t + (b − u) τ (1 − e^{−t/τ})
        return bz * t + (b - bz) * tau * -math.expm1(-t / tau)

    pieces = []
    if b != 0.0 and bz != 0.0 and (b > 0) != (bz > 0):
        t_cross = tau * math.log1p(-b / bz)  # B(t) = 0
        if t_cross < dt:
            pieces.append(psi(t_cross))
            pieces.append(psi(dt) - pieces[0])
            return pieces, bz + (b - bz) * math.exp(-dt / tau)
    pieces.append(psi(dt))
    return pieces, bz + (b - bz) * math.exp(-dt / tau)


def lagged_predict(states: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                   segments: Sequence[tuple[float, float]], applied_field: float, tau: float
                   ) -> tuple[FloatArray, float]:
    """States (N, 3) after the command ``segments`` [(duration s, Bz T), ...] under the lag (exact:
    each monotone piece of ψ is one arc), and the applied field [T] at the end."""
    s = np.array(states, dtype=float)
    qm = np.asarray(charge_to_mass, dtype=float)
    b = float(applied_field)
    for dt, bz in segments:
        pieces, b = lagged_pieces(b, float(bz), float(dt), tau)
        for dpsi in pieces:
            if dpsi != 0.0:
                s = arc(s, radius, qm * dpsi)
    return s, b


def applied_after(applied_field: float, segments: Sequence[tuple[float, float]], tau: float) -> float:
    """The applied field [T] after the command ``segments`` [(duration s, Bz T), ...]."""
    b = float(applied_field)
    for dt, bz in segments:
        b = float(bz) if tau <= 0.0 else float(bz) + (b - float(bz)) * math.exp(-max(0.0, float(dt)) / tau)
    return b


def settle_time(tau: float, applied_field: float, speed_per_tesla: float, tolerance: float) -> float:
    """Seconds after the field-off command until the coasting robots are within ``tolerance`` [m] of
    where they stop: the rest of the walk is τ B e^{−t/τ}, moving a robot at most
    ``speed_per_tesla`` (R q/m, [m/(T s)]) times that."""
    left = tau * abs(float(applied_field)) * float(speed_per_tesla)
    if tau <= 0.0 or left <= tolerance:
        return 0.0
    return tau * math.log(left / max(tolerance, 1e-300))


def uncompensated_turn_shift(tau: float) -> float:
    """How far [s of ψ at unit field] a reversal after a long segment turns early without
    compensation: τ ln 2 (the applied field needs τ ln 2 to cross zero, while the command walks back)."""
    return tau * math.log(2.0)


__all__ = ["applied_after", "compensate", "first_sign", "lagged_pieces", "lagged_predict", "plan_start",
           "settle_time", "uncompensated_turn_shift", "without_pauses"]
