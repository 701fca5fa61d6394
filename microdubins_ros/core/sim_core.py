"""The simulator's ROS-free core: N robots, one field, exact arcs between field changes.

Time is integer nanoseconds of sim time.  ``advance(t)`` applies every queued field change due
by ``t`` exactly at its stamp (the state is integrated in closed form up to the change, then the
new field is used), so the state at any instant is exact whatever the publish rate.  The
optional disturbance is process noise, drawn per integration piece and only while the field is
on (a robot at rest stays at rest): a turn-rate error ``N(0, σ_u²)`` [rad/s] held constant over
the piece (so the arc is still exact), and a position random walk ``N(0, σ_p² dt)`` per axis.
With ``coil_time_constant`` τ > 0 the field acting on the robots follows the applied set-point
through a first-order lag (``core.coil``: exact, the arcs split where the field changes sign).
With an ``arena`` a robot's disc (``body_radius``) never enters an obstacle: a robot whose arc
would enter one stops at the exact contact (``core.arena_clearance``) while its heading keeps
turning with the field (a robot always moves forwards, whatever the field's sign, so it stays
pressed to the obstacle until it points away from it, then moves on along its arc).  Each new contact is a
``ContactEvent`` in ``contacts`` (the simulator node reports them on /diagnostics).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .arena import Arena
from .arena_clearance import Arcs, first_contact_of, nearest_owner
from .camera import Camera
from .coil import coil_field, coil_pieces
from .field_queue import FieldQueue
from .model import wrap_angle
from .propagation import arc
from .units import NS_PER_S, FloatArray

#: A lagged field switched off counts as gone (robots at rest) below this share of the last command.
COIL_REST = 1e-9


@dataclass
class Disturbance:
    """Process noise; zero standard deviations switch it off."""

    turn_rate_std: float = 0.0  # rad/s
    position_std: float = 0.0  # m / sqrt(s)
    seed: int = 0

    @property
    def enabled(self) -> bool:
        return self.turn_rate_std > 0.0 or self.position_std > 0.0


@dataclass
class FieldEvent:
    """A field change that took effect: when, the new Bz, and the states at that instant."""

    stamp_ns: int
    bz: float
    states: FloatArray


@dataclass(frozen=True)
class ContactEvent:
    """Robot ``robot`` (0-based) touched ``obstacle`` at sim time ``stamp_ns`` with its centre at ``point``."""

    robot: int
    obstacle: str
    stamp_ns: int
    point: tuple[float, float]


@dataclass
class SimCore:
    """Vectorised state (N, 3: x, y, α) of every robot and the field acting on them."""

    initial: FloatArray
    radius: FloatArray
    charge_to_mass: FloatArray
    disturbance: Disturbance = field(default_factory=Disturbance)
    t_ns: int = 0
    bz: float = 0.0
    max_field: float = 1e3  # |Bz| [T] above which a command is refused (a finite state whatever arrives)
    coil_time_constant: float = 0.0  # τ [s] of the coil's first-order lag; 0 = the field switches at once
    arena: Arena | None = None  # obstacles the robots' discs cannot enter (None: an open plane)
    body_radius: FloatArray | float = 0.0  # each robot's disc [m] (0: a point)

    def __post_init__(self) -> None:
        self.initial = np.array(self.initial, dtype=float).reshape(-1, 3)
        n = self.initial.shape[0]
        self.radius = np.broadcast_to(np.asarray(self.radius, dtype=float), (n,)).copy()
        self.charge_to_mass = np.broadcast_to(np.asarray(self.charge_to_mass, dtype=float), (n,)).copy()
        if np.any(self.radius <= 0) or np.any(self.charge_to_mass <= 0):
            raise ValueError("radius and charge_to_mass must be > 0")
        if not np.all(np.isfinite(self.initial)):
            raise ValueError("initial states must be finite")
        self.state = self.initial.copy()
        self.bz_coil = 0.0  # the field acting on the robots [T] (= bz without a lag)
        self.bz_on = 0.0    # |Bz| of the last field-on command [T]
        self.queue = FieldQueue()
        self.rng = np.random.default_rng(self.disturbance.seed)
        self.body: FloatArray = np.broadcast_to(np.asarray(self.body_radius, dtype=float), (n,)).copy()
        if not np.all(np.isfinite(self.body)) or np.any(self.body < 0):
            raise ValueError("body_radius must be finite and >= 0")
        if self.arena is not None and self.arena.is_empty:
            self.arena = None
        self.touching: list[str | None] = [None] * n  # the obstacle each robot rests against
        self.contacts: list[ContactEvent] = []  # new contacts, oldest first (the node takes them)
        if self.arena is not None:
            depth, _ = nearest_owner(self.initial[:, :2], self.arena)
            inside = np.flatnonzero(depth < self.body - 1e-9)
            if inside.size:
                raise ValueError(f"robot {int(inside[0]) + 1} starts with its disc inside an obstacle "
                                 f"(clearance {float(depth[inside[0]] - self.body[inside[0]]):.6g} m)")

    @property
    def n(self) -> int:
        return int(self.state.shape[0])

    @property
    def acting_field(self) -> float:
        """Bz acting on the robots now [T]: the lagged coil's field, or the applied one without a lag."""
        return self.bz_coil if self.coil_time_constant > 0.0 else self.bz

    def turn_rates(self) -> FloatArray:
        """Each robot's turn rate now, α̇ = (q/m) Bz [rad/s] (+ is counter-clockwise; no disturbance)."""
        rates: FloatArray = self.charge_to_mass * self.acting_field
        return rates

    def command(self, stamp_ns: int, bz: float) -> FieldEvent | None:
        """Receive a field command; returns the event if it took effect immediately.

        Raises ValueError (and changes nothing) for a non-finite Bz or |Bz| > ``max_field``.
        """
        if not np.isfinite(bz):
            raise ValueError(f"Bz must be finite, got {bz}")
        if abs(bz) > self.max_field:
            raise ValueError(f"|Bz| = {abs(bz):.3g} T is above max_field = {self.max_field:g} T")
        if self.queue.push(stamp_ns, bz, self.t_ns):
            return self._apply(self.t_ns, bz)
        return None

    def advance(self, t_ns: int) -> list[FieldEvent]:
        """Move every robot to sim time ``t_ns``, applying due field changes at their stamps."""
        if t_ns < self.t_ns:
            raise ValueError("sim time cannot go backwards")
        events = []
        for stamp, bz in self.queue.pop_due(t_ns):
            self._integrate(stamp)
            events.append(self._apply(stamp, bz))
        self._integrate(t_ns)
        return events

    def stop(self) -> FieldEvent | None:
        """Field off now and every pending command dropped (nobody is in charge of the field);
        the event if anything changed."""
        changed = self.bz != 0.0 or len(self.queue) > 0
        self.queue.clear()
        return self._apply(self.t_ns, 0.0) if changed else None

    def reset(self) -> None:
        """Back to the initial states with the field off and nothing pending (time runs on)."""
        self.state = self.initial.copy()
        self.queue.clear()
        self.bz = 0.0
        self.bz_coil = 0.0
        self.touching = [None] * self.n

    def _apply(self, stamp_ns: int, bz: float) -> FieldEvent:
        self.bz = float(bz)
        self.bz_on = abs(self.bz) if self.bz != 0.0 else self.bz_on
        return FieldEvent(stamp_ns, self.bz, self.state.copy())

    def _integrate(self, t_ns: int) -> None:
        dt = (t_ns - self.t_ns) / NS_PER_S
        self.t_ns = max(self.t_ns, t_ns)
        tau = self.coil_time_constant
        if tau > 0.0:
            if dt <= 0.0 or (self.bz == 0.0 and self.bz_coil == 0.0):
                return
            pieces = coil_pieces(self.bz_coil, self.bz, tau, dt)
            decayed = coil_field(self.bz_coil, self.bz, tau, dt)
            # switched off and decayed to nothing (COIL_REST of the last command): at rest from
            # here on, so the disturbances, which act while the field is on, stop too
            rest = self.bz == 0.0 and abs(decayed) <= COIL_REST * self.bz_on
            self.bz_coil = 0.0 if rest else decayed
            if not pieces:
                return
            turns = [self.charge_to_mass * integral for integral in pieces]
        elif dt <= 0.0 or self.bz == 0.0:
            return
        else:
            turns = [self.charge_to_mass * self.bz * dt]
        d = self.disturbance
        if d.turn_rate_std > 0.0:  # the rate error over the whole piece, on its last arc
            turns[-1] = turns[-1] + self.rng.normal(0.0, d.turn_rate_std, self.n) * dt
        t_begin = t_ns - int(round(dt * NS_PER_S))
        for k, dalpha in enumerate(turns):  # (lagged pieces: contact times shared out evenly, an estimate)
            self.state = self._move(dalpha, t_begin + int(round(k * dt / len(turns) * NS_PER_S)),
                                    int(round(dt / len(turns) * NS_PER_S)))
        self.state[:, 2] = wrap_angle(self.state[:, 2])  # α stays in [−π, π): no overflow, full precision
        if d.position_std > 0.0:
            before = self.state[:, :2].copy()
            self.state[:, :2] += self.rng.normal(0.0, d.position_std * np.sqrt(dt), (self.n, 2))
            if self.arena is not None:  # a random walk into an obstacle is not taken
                depth, _ = nearest_owner(self.state[:, :2], self.arena)
                into = depth < self.body
                self.state[into, :2] = before[into]

    def _move(self, dalpha: FloatArray, t0_ns: int, span_ns: int) -> FloatArray:
        """The states after every robot turns by ``dalpha`` (N,) over [t0, t0 + span] [ns]: along
        its exact arc, or to its first contact with the arena (a ``ContactEvent`` when it is new)."""
        moved = arc(self.state, self.radius, dalpha)
        if self.arena is None:
            return moved
        for i in np.flatnonzero(dalpha != 0.0):
            arcs = Arcs.of_states(self.state[i:i + 1], self.radius[i:i + 1], dalpha[i:i + 1])
            hit = first_contact_of(arcs, self.body[i:i + 1], self.arena, np.zeros(1),
                                   np.array([abs(float(dalpha[i]))]))
            if hit is None:
                self.touching[i] = None
                continue
            turn = np.array([math.copysign(hit.delta, float(dalpha[i]))])
            moved[i] = arc(self.state[i:i + 1], self.radius[i:i + 1], turn)[0]
            moved[i, 2] = self.state[i, 2] + dalpha[i]  # the field still turns it: it leaves once it points away
            if self.touching[i] != hit.label:
                stamp = t0_ns + int(round(min(hit.time, 1.0) * span_ns))
                self.contacts.append(ContactEvent(int(i), hit.label, stamp, hit.point))
            self.touching[i] = hit.label
        return moved


def true_charge_to_mass(configured: FloatArray, error: float, seed: int) -> FloatArray:
    """Each robot's true q/m: configured × (1 + ε), ε ~ N(0, error²) drawn once from ``seed``
    (the factor is kept ≥ 0.05 so that every robot still turns the right way)."""
    qm = np.asarray(configured, dtype=float)
    if error <= 0.0:
        same: FloatArray = qm.copy()
        return same
    eps = np.random.default_rng(seed).normal(0.0, error, qm.shape)
    out: FloatArray = qm * np.maximum(1.0 + eps, 0.05)
    return out


def advance_with_camera(core: SimCore, camera: Camera | None, t_ns: int, rendered: bool) -> list[FieldEvent]:
    """Integrate ``core`` to ``t_ns``, taking each camera exposure due on the way at its exact
    instant (``rendered``: the scene for the renderer, else detections); the field events applied
    on the way, in order.  The simulator node and the closed-loop runner both step this way."""
    events: list[FieldEvent] = []
    if camera is not None:
        for exposure in camera.exposures_until(t_ns):
            events += core.advance(exposure)
            if rendered:
                camera.capture(exposure, core.state, core.turn_rates())
            else:
                camera.expose(exposure, core.state)
    events += core.advance(t_ns)
    return events


class ScaledClock:
    """Sim time that runs ``real_time_factor`` × wall time (monotonic) and can be paused."""

    def __init__(self, real_time_factor: float, start_ns: int,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.rtf = float(real_time_factor)
        self.paused = False
        self._wall_fn = wall
        self._wall = wall()
        self._sim_s = start_ns / NS_PER_S

    def set_real_time_factor(self, real_time_factor: float) -> None:
        """Run at ``real_time_factor`` from now on (the time so far counted at the old one)."""
        self.now_ns()
        self.rtf = float(real_time_factor)

    def now_ns(self, not_before_ns: int = 0) -> int:
        """Advance by the scaled wall time since the last call; sim time [ns], never below ``not_before_ns``."""
        wall = self._wall_fn()
        if not self.paused:
            self._sim_s += (wall - self._wall) * self.rtf
        self._wall = wall
        return max(not_before_ns, int(round(self._sim_s * NS_PER_S)))
