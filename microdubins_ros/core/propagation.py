"""Exact propagation of N robots under one piecewise-constant field, in closed form.

Between field changes every robot moves on a circular arc (eq. 8), so no ODE is stepped: an arc
of turn ``dα = (q/m) Bz dt`` moves the robot along its chord, of length ``2R sin(|dα|/2)`` in
the direction of the mid-arc velocity ``(sin ᾱ, −cos ᾱ)``, ``ᾱ = α + dα/2``.  The chord form is
well conditioned for tiny arcs.  Everything is vectorised over robots (axis −2 of a state array
of shape (..., N, 3) holding x, y, α) and over query times.
"""
from __future__ import annotations

import numpy as np

from .schedule import Schedule
from .units import FloatArray


def _as_states(state: FloatArray) -> FloatArray:
    s = np.asarray(state, dtype=float)
    if s.shape[-1] != 3:
        raise ValueError(f"states must have shape (..., 3) for x, y, alpha; got {s.shape}")
    return s


def arc(state: FloatArray, radius: FloatArray | float, dalpha: FloatArray | float) -> FloatArray:
    """State after turning by ``dalpha`` [rad] (signed, + is counter-clockwise) on radius R."""
    s = _as_states(state)
    dalpha = np.asarray(dalpha, dtype=float)
    chord = 2.0 * np.asarray(radius, dtype=float) * np.sin(0.5 * np.abs(dalpha))
    mid = s[..., 2] + 0.5 * dalpha
    x = s[..., 0] + chord * np.sin(mid)
    out = np.empty(np.shape(x) + (3,))       # (filled in place: np.stack costs more than the arc itself)
    out[..., 0] = x
    out[..., 1] = s[..., 1] - chord * np.cos(mid)
    out[..., 2] = s[..., 2] + dalpha
    return out


def turn_angles(charge_to_mass: FloatArray | float, durations: FloatArray,
                bz: FloatArray) -> FloatArray:
    """Signed turn of every robot in every segment, (M, N): (q/m)_j · Bz_k · dt_k."""
    qm = np.atleast_1d(np.asarray(charge_to_mass, dtype=float))
    dt = np.asarray(durations, dtype=float).reshape(-1)
    b = np.asarray(bz, dtype=float).reshape(-1)
    if dt.shape != b.shape:
        raise ValueError(f"{dt.size} durations but {b.size} field values")
    if np.any(dt < 0) or not np.all(np.isfinite(dt)) or not np.all(np.isfinite(b)):
        raise ValueError("durations must be finite and >= 0, field values finite")
    turns: FloatArray = (b * dt)[:, None] * qm[None, :]
    return turns


def boundary_states(state0: FloatArray, radius: FloatArray | float,
                    charge_to_mass: FloatArray | float, durations: FloatArray,
                    bz: FloatArray) -> FloatArray:
    """States at t_0 = 0, t_1, ..., t_M (segment ends): shape (M + 1, N, 3)."""
    s = np.atleast_2d(_as_states(state0))
    dal = turn_angles(charge_to_mass, durations, bz)
    out = np.empty((dal.shape[0] + 1,) + s.shape)
    out[0] = s
    for k in range(dal.shape[0]):
        out[k + 1] = arc(out[k], radius, dal[k])
    return out


def propagate(state0: FloatArray, radius: FloatArray | float, charge_to_mass: FloatArray | float,
              durations: FloatArray, bz: FloatArray) -> FloatArray:
    """Final states (N, 3) after the whole field schedule."""
    final: FloatArray = boundary_states(state0, radius, charge_to_mass, durations, bz)[-1]
    return final


def states_at(state0: FloatArray, radius: FloatArray | float, charge_to_mass: FloatArray | float,
              durations: FloatArray, bz: FloatArray, times: FloatArray) -> FloatArray:
    """States at arbitrary ``times`` (K,), shape (K, N, 3); the field is off before 0 and after T."""
    bounds = boundary_states(state0, radius, charge_to_mass, durations, bz)
    starts = np.concatenate([[0.0], np.cumsum(np.asarray(durations, dtype=float))])
    t = np.clip(np.asarray(times, dtype=float).reshape(-1), 0.0, starts[-1])
    if len(starts) == 1:
        return np.repeat(bounds[:1], t.size, axis=0)
    k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(starts) - 2)
    qm = np.atleast_1d(np.asarray(charge_to_mass, dtype=float))
    dal = (np.asarray(bz, dtype=float)[k] * (t - starts[k]))[:, None] * qm[None, :]
    return arc(bounds[k], radius, dal)


def schedule_field(schedule: Schedule, field_magnitude: float = 1.0) -> tuple[FloatArray, FloatArray]:
    """(durations, Bz values) of a ``Schedule`` under a field of magnitude |B| [T]."""
    return schedule.durations, schedule.signs.astype(float) * float(field_magnitude)


def sample(state0: FloatArray, radius: FloatArray | float, charge_to_mass: FloatArray | float,
           durations: FloatArray, bz: FloatArray, max_step: float | None = None,
           per_segment: int = 64) -> tuple[FloatArray, FloatArray]:
    """Times and states (K, N, 3) along the schedule, including every switching point exactly.

    ``per_segment`` samples cover each segment (more with ``max_step``, a bound on the time
    between samples): enough for smooth plots and ``nav_msgs/Path`` messages.
    """
    starts = np.concatenate([[0.0], np.cumsum(np.asarray(durations, dtype=float))])
    pieces = []
    for a, b in zip(starts[:-1], starts[1:], strict=True):
        n = per_segment if max_step is None else max(per_segment, int(np.ceil((b - a) / max_step)))
        pieces.append(np.linspace(a, b, n + 1)[:-1] if b > a else np.empty(0))
    pieces.append(starts[-1:])
    times = np.concatenate(pieces)
    return times, states_at(state0, radius, charge_to_mass, durations, bz, times)
