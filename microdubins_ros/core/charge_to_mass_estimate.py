"""The planner's use of a q/m estimate (``/robots/charge_to_mass_estimate``): only values in a
plausible band around the configured q/m, and only while it is fresh.  A value of 1e308 would give
a plan of 4e-308 s, one of 1e-9 a plan that never ends; a bridge that stopped publishing leaves
an estimate nobody keeps up to date.  ROS-free.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .units import NS_PER_S, BoolArray, FloatArray


class ChargeToMassEstimate:
    """The latest estimate (N,) [C/kg] and when it came, against the configured values."""

    def __init__(self, configured: FloatArray) -> None:
        self.configured = np.asarray(configured, dtype=float)
        self.values: FloatArray | None = None
        self.received_ns = 0

    def plausible(self, values: FloatArray, band: float) -> BoolArray:
        """Entries finite and within [configured / band, configured × band]."""
        with np.errstate(invalid="ignore"):
            ok: BoolArray = np.isfinite(values) & (values >= self.configured / band) & \
                (values <= self.configured * band)
        return ok

    def offer(self, values: FloatArray, t_ns: int, band: float, names: Sequence[str]) -> str | None:
        """Take a new estimate received at ``t_ns``; the refused entries (not NaN, which means
        "none yet", but outside the band) described for a warning, or None."""
        values = np.asarray(values, dtype=float)
        self.values, self.received_ns = values.copy(), int(t_ns)
        bad = ~self.plausible(values, band) & ~np.isnan(values)
        if not bad.any():
            return None
        return ", ".join(f"{names[int(i)]} {values[i]:.6g} C/kg (configured {self.configured[i]:.6g}, accepted "
                         f"{self.configured[i] / band:.6g} to {self.configured[i] * band:.6g})"
                         for i in np.flatnonzero(bad))

    def current(self, t_ns: int, band: float, timeout: float) -> FloatArray:
        """The q/m to plan with at ``t_ns``: the estimate where plausible and at most ``timeout``
        [s] old, else the configured value."""
        if self.values is None or abs(int(t_ns) - self.received_ns) > timeout * NS_PER_S:
            return self.configured
        use: FloatArray = np.where(self.plausible(self.values, band), self.values, self.configured)
        return use
