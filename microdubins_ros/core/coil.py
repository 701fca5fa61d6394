"""A coil whose field follows its set-point through a first-order lag, integrated exactly.

With time constant τ and a set-point b held from t0 on, the field is
``Bz(t0 + s) = b + (B0 − b) e^(−s/τ)`` (B0 the field at t0).  A robot's turn is ``(q/m) ∫Bz dt``
and its speed ``(q/m) |Bz| R``: while Bz keeps one sign the path is an arc of the robot's own
circle whatever Bz(t) does, so the exact motion over a piece is ``propagation.arc`` with
``dα = (q/m) ∫Bz dt``.  Bz(t) is monotonic between set-point changes, so it changes sign at most
once, at ``s* = τ ln(1 − B0/b)`` (B0 and b of opposite signs): the piece is then split there
into two arcs (CCW then CW, or the reverse).  ROS-free.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .field_queue import FieldTimeline
from .propagation import arc
from .units import NS_PER_S, FloatArray


def coil_field(b0: float, setpoint: float, tau: float, dt: float) -> float:
    """Field [T] after ``dt`` [s] with set-point ``setpoint`` held, from ``b0``; τ = 0: no lag."""
    if tau <= 0.0:
        return float(setpoint) if dt > 0.0 else float(b0)
    return float(setpoint + (b0 - setpoint) * math.exp(-dt / tau))


def coil_integral(b0: float, setpoint: float, tau: float, dt: float) -> float:
    """∫ Bz dt [T s] over ``dt`` [s] with the set-point held (closed form; expm1 for tiny dt)."""
    if dt <= 0.0:
        return 0.0
    if tau <= 0.0:
        return float(setpoint) * dt
    return float(setpoint * dt + (b0 - setpoint) * tau * -math.expm1(-dt / tau))


def coil_pieces(b0: float, setpoint: float, tau: float, dt: float) -> list[float]:
    """Signed ∫Bz [T s] over ``dt`` split where Bz changes sign: one value, or two of opposite
    signs (zero pieces are left out)."""
    if dt <= 0.0:
        return []
    if tau > 0.0 and b0 * setpoint < 0.0:
        s_zero = tau * math.log(1.0 - b0 / setpoint)
        if s_zero < dt:
            first = coil_integral(b0, setpoint, tau, s_zero)
            second = coil_integral(0.0, setpoint, tau, dt - s_zero)  # from Bz = 0 at s*
            return [v for v in (first, second) if v != 0.0]
    total = coil_integral(b0, setpoint, tau, dt)
    return [total] if total != 0.0 else []


def lagged_arcs(states: FloatArray, radius: FloatArray, charge_to_mass: FloatArray,
                pieces: Sequence[float]) -> FloatArray:
    """States after the signed field integrals ``pieces`` (each of constant sign)."""
    s = np.asarray(states, dtype=float)
    for integral in pieces:
        s = arc(s, radius, np.asarray(charge_to_mass) * integral)
    return s


class LaggedField:
    """The coil field over time from a history of set-point changes (stamped, as on
    /field/applied: a ``FieldTimeline`` of set-points) and the time constant τ: the
    sign-constant pieces of ∫Bz over any interval.

    History older than ``memory`` time constants before a query is treated as settled (the
    neglected term is below e^−memory of the field).
    """

    def __init__(self, tau: float = 0.0, memory: float = 40.0) -> None:
        self.tau = max(0.0, float(tau))
        self.memory = memory
        self.setpoints = FieldTimeline()  # the set-points over time (the supersede rule)

    def applied(self, stamp_ns: int, bz: float) -> None:
        """A set-point change that took effect at ``stamp_ns`` (later ones are dropped first)."""
        self.setpoints.command(int(stamp_ns), bz)

    def setpoint_at(self, t_ns: int) -> float:
        """The set-point in effect at ``t_ns`` [T]."""
        return self.setpoints.bz_at(t_ns)

    def bz_at(self, t_ns: int) -> float:
        """The coil's field at ``t_ns`` [T]."""
        if self.tau <= 0.0:
            return self.setpoint_at(t_ns)
        start = max(self.setpoints.stamps[0], t_ns - int(self.memory * self.tau * NS_PER_S))
        b = self.setpoint_at(start)
        for dt, sp in self.setpoints.segments(start, t_ns):
            b = coil_field(b, sp, self.tau, dt)
        return b

    def pieces(self, t0_ns: int, t1_ns: int) -> list[float]:
        """Signed ∫Bz [T s] over [t0, t1], split into pieces of constant sign."""
        b = self.bz_at(t0_ns)
        out: list[float] = []
        for dt, sp in self.setpoints.segments(t0_ns, t1_ns):
            out += coil_pieces(b, sp, self.tau, dt)
            b = coil_field(b, sp, self.tau, dt)
        return out

    def prune(self, before_ns: int) -> None:
        """Forget set-points superseded well before ``before_ns`` (keeps what queries after it need)."""
        self.setpoints.prune(before_ns - int(self.memory * self.tau * NS_PER_S))
