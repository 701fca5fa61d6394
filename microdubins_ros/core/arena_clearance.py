"""Exact clearance of circular arcs from an arena, and the first contact of a robot's disc.

An arc is a centre c, a radius R, a start angle β0 (of the point about c) and a signed sweep s
(+ counter-clockwise): the point c + R (cos β, sin β), β from β0 to β0 + s.  A robot turning
with signed rate ω from state (x, y, α) is on such an arc (``Arcs.of_states``: c = (x, y) +
sign(ω) R (cos α, sin α), β0 = α + π if ω > 0 else α, s = ω t; a robot at rest is an arc of R 0).

Distances in closed form, never from samples:

* point to arc: the radial distance |‖p − c‖ − R| if p's angle lies within the arc, else the
  nearer end point;
* arc to segment: 0 if they intersect (line–circle roots inside both), else the least of the
  arc's end points to the segment, the segment's end points to the arc, and the pair through the
  centre: the segment's point nearest c and the arc's point at its angle, |ρ − R| (the only
  interior critical point of the distance);
* arc to a solid disc, box or polygon: the point–arc distance less the disc radius; 0 if the arc
  starts inside the box or polygon, else the least distance to its edges.

A robot's disc of radius b touches an obstacle where the signed distance (negative inside) of its
centre falls below b.  ``first_contact`` finds the first such time: the arc's crossings of the
boundary of the obstacle inflated by b (the edges' offset lines at ±b, circles of radius b about
the vertices, the disc of radius r + b) are solved in closed form (line–circle and circle–circle),
the arc is cut at them, and the signed distance is evaluated in the middle of each piece (no
piece holds a crossing, so one value decides it); the first piece deeper than ``tol`` gives the
contact at its start — exact up to rounding, and a graze shallower than ``tol`` is not a contact.

Bounding boxes filter the (arc, obstacle) pairs first.  Batch arcs where possible: one call
costs about 1 ms of numpy overhead (``first_contact``), and each arc that does come near an
obstacle about as much again; ``first_contact_of`` (the earliest among K arcs, stopping at it)
and ``arc_contacts`` (every arc's own) take K arcs at once.  ROS-free.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .arena import Arena, ArenaGeometry
from .units import TWO_PI, BoolArray, FloatArray, IntArray

#: Tolerance of the contact test, relative to the scene's scale [m] (as ``limits.GEOM_RTOL``).
CONTACT_RTOL = 1e-12
#: Most arc–owner products compared at once by the bounding-box filter.
CHUNK = 1 << 21


@dataclass(frozen=True)
class Arcs:
    """K arcs: ``center`` (K, 2) [m], ``radius`` (K,) [m], ``start`` (K,) [rad], ``sweep`` (K,) signed [rad]."""

    center: FloatArray
    radius: FloatArray
    start: FloatArray
    sweep: FloatArray

    @classmethod
    def of_states(cls, states: FloatArray, radius: FloatArray, turn: FloatArray) -> Arcs:
        """The arcs robots at ``states`` (K, 3: x, y, α) with radii R (K,) trace turning by ``turn`` (K,)
        [rad, signed] (the model's convention; a turn of 0 is the robot at rest)."""
        s = np.asarray(states, dtype=float).reshape(-1, 3)
        k = s.shape[0]
        turn = np.broadcast_to(np.asarray(turn, dtype=float), (k,))
        sgn = np.sign(turn)
        r = np.broadcast_to(np.asarray(radius, dtype=float), (k,)) * (sgn != 0)
        c = s[:, :2] + (sgn * r)[:, None] * np.stack([np.cos(s[:, 2]), np.sin(s[:, 2])], axis=1)
        return cls(c, r, s[:, 2] + np.where(sgn > 0, math.pi, 0.0), turn.copy())

    def __len__(self) -> int:
        return int(self.radius.size)

    def take(self, idx: IntArray) -> Arcs:
        return Arcs(self.center[idx], self.radius[idx], self.start[idx], self.sweep[idx])

    def at(self, delta: FloatArray) -> FloatArray:
        """(K, 2) points after turning ``delta`` (K,) ≥ 0 [rad] along each arc."""
        beta = self.start + np.sign(self.sweep) * delta
        out: FloatArray = self.center + self.radius[:, None] * np.stack([np.cos(beta), np.sin(beta)], axis=-1)
        return out

    def ends(self) -> tuple[FloatArray, FloatArray]:
        return self.at(np.zeros_like(self.radius)), self.at(np.abs(self.sweep))

    def bounds(self) -> FloatArray:
        """(K, 4) each arc's exact bounding box x0, y0, x1, y1: its end points and the circle's
        axis-extreme points that lie within the sweep."""
        a, b = self.ends()
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        ext = in_arc(np.array([0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi])[None, :],
                     self.start[:, None], self.sweep[:, None]) & (self.radius[:, None] > 0)
        c, r = self.center, self.radius
        x1 = np.where(ext[:, 0], c[:, 0] + r, hi[:, 0])
        y1 = np.where(ext[:, 1], c[:, 1] + r, hi[:, 1])
        x0 = np.where(ext[:, 2], c[:, 0] - r, lo[:, 0])
        y0 = np.where(ext[:, 3], c[:, 1] - r, lo[:, 1])
        return np.stack([x0, y0, x1, y1], axis=1)


def in_arc(phi: FloatArray, start: FloatArray, sweep: FloatArray) -> BoolArray:
    """Whether angle ``phi`` lies on the arc from ``start`` over signed ``sweep`` (broadcast)."""
    lo = np.where(sweep >= 0, start, start + sweep)
    inside: BoolArray = np.mod(phi - lo, TWO_PI) <= np.abs(sweep)
    return inside


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    """Dot products over the last axis (of length 2)."""
    out: FloatArray = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]
    return out


def _norm(v: FloatArray) -> FloatArray:
    out: FloatArray = np.hypot(v[..., 0], v[..., 1])
    return out


def _arc_point(c: FloatArray, r: FloatArray, beta: FloatArray) -> FloatArray:
    out: FloatArray = c + r[..., None] * np.stack([np.cos(beta), np.sin(beta)], axis=-1)
    return out


def point_segment_distance(p: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Distance [m] from points ``p`` (..., 2) to segments ``a``–``b`` (..., 2)."""
    u = b - a
    uu = _dot(u, u)
    s = np.clip(_dot(p - a, u) / np.where(uu > 0, uu, 1.0), 0.0, 1.0)
    return _norm(p - a - s[..., None] * u)


def point_arc_distance(p: FloatArray, c: FloatArray, r: FloatArray, start: FloatArray,
                       sweep: FloatArray) -> FloatArray:
    """Distance [m] from points ``p`` (..., 2) to arcs (centre, radius, start, signed sweep)."""
    v = p - c
    rho = np.hypot(v[..., 0], v[..., 1])
    phi = np.arctan2(v[..., 1], v[..., 0])
    e0, e1 = _arc_point(c, r, start), _arc_point(c, r, start + sweep)
    ends = np.minimum(_norm(p - e0), _norm(p - e1))
    d: FloatArray = np.where(in_arc(phi, start, sweep), np.abs(rho - r), ends)
    return d


def arc_segment_distance(c: FloatArray, r: FloatArray, start: FloatArray, sweep: FloatArray,
                         a: FloatArray, b: FloatArray) -> FloatArray:
    """Exact distance [m] between arcs and segments ``a``–``b`` (broadcast; module docstring)."""
    e0, e1 = _arc_point(c, r, start), _arc_point(c, r, start + sweep)
    d = np.minimum(np.minimum(point_segment_distance(e0, a, b), point_segment_distance(e1, a, b)),
                   np.minimum(point_arc_distance(a, c, r, start, sweep), point_arc_distance(b, c, r, start, sweep)))
    u = b - a
    uu = _dot(u, u)
    safe = np.where(uu > 0, uu, 1.0)
    w = a - c
    s = np.clip(-_dot(w, u) / safe, 0.0, 1.0)
    f = w + s[..., None] * u                                          # foot of c, relative to c
    rho = np.hypot(f[..., 0], f[..., 1])
    d = np.where(in_arc(np.arctan2(f[..., 1], f[..., 0]), start, sweep), np.minimum(d, np.abs(rho - r)), d)
    half_b = _dot(w, u)                                               # |w + t u|² = r²
    disc = half_b * half_b - uu * (_dot(w, w) - r * r)
    root = np.sqrt(np.maximum(disc, 0.0))
    for t in ((-half_b - root) / safe, (-half_b + root) / safe):
        q = w + t[..., None] * u
        hit = (disc >= 0) & (uu > 0) & (t >= 0) & (t <= 1) & in_arc(np.arctan2(q[..., 1], q[..., 0]), start, sweep)
        d = np.where(hit, 0.0, d)
    out: FloatArray = d
    return out


def arc_disc_distance(c: FloatArray, r: FloatArray, start: FloatArray, sweep: FloatArray,
                      center: FloatArray, radius: FloatArray) -> FloatArray:
    """Exact distance [m] between arcs and solid discs (0 where an arc enters one)."""
    d: FloatArray = np.maximum(point_arc_distance(center, c, r, start, sweep) - radius, 0.0)
    return d


def _box_edges(box: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(a, b), each (..., 4, 2): the four edges of boxes (..., 4: x0, y0, x1, y1), counter-clockwise."""
    x, y = box[..., [0, 2, 2, 0]], box[..., [1, 1, 3, 3]]
    a = np.stack([x, y], axis=-1)
    return a, np.roll(a, -1, axis=-2)


def arc_box_distance(c: FloatArray, r: FloatArray, start: FloatArray, sweep: FloatArray,
                     box: FloatArray) -> FloatArray:
    """Exact distance [m] between arcs and solid axis-aligned boxes (..., 4: x0, y0, x1, y1)."""
    a, b = _box_edges(box)
    d = np.min(arc_segment_distance(c[..., None, :], r[..., None], start[..., None], sweep[..., None], a, b), axis=-1)
    p = _arc_point(c, r, start)
    inside = (p[..., 0] >= box[..., 0]) & (p[..., 0] <= box[..., 2]) & (p[..., 1] >= box[..., 1]) & \
        (p[..., 1] <= box[..., 3])
    out: FloatArray = np.where(inside, 0.0, d)
    return out


# ---- signed distances of points --------------------------------------------------------------

def _crossings(p: FloatArray, a: FloatArray, b: FloatArray) -> BoolArray:
    """Whether the ray from ``p`` towards +x crosses edge a–b (even–odd rule)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        straddle = (a[..., 1] > p[..., 1]) != (b[..., 1] > p[..., 1])
        x = a[..., 0] + (p[..., 1] - a[..., 1]) * (b[..., 0] - a[..., 0]) / (b[..., 1] - a[..., 1])
    out: BoolArray = straddle & (p[..., 0] < x)
    return out


def signed_distance(points: FloatArray, geo: ArenaGeometry, owners: IntArray) -> FloatArray:
    """Signed distance [m] (negative inside) of each point (K, 2) from owner ``owners[k]``."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    o = np.asarray(owners, dtype=np.int64).reshape(-1)
    out = np.empty(o.size)
    npoly, nd = geo.n_polygons, geo.n_discs
    poly = np.flatnonzero(o < npoly)
    if poly.size:
        counts = geo.poly_edges[o[poly] + 1] - geo.poly_edges[o[poly]]
        rep = np.repeat(np.arange(poly.size), counts)
        first = np.repeat(geo.poly_edges[o[poly]] - np.cumsum(counts) + counts, counts)
        e = geo.edges[first + np.arange(rep.size)]
        pp = p[poly][rep]
        dist = point_segment_distance(pp, e[:, 0], e[:, 1])
        starts = np.cumsum(counts) - counts
        dmin = np.minimum.reduceat(dist, starts)
        odd = np.add.reduceat(_crossings(pp, e[:, 0], e[:, 1]).astype(np.int64), starts) % 2 == 1
        out[poly] = np.where(odd, -dmin, dmin)
    disc = np.flatnonzero((o >= npoly) & (o < npoly + nd))
    if disc.size:
        dd = geo.discs[o[disc] - npoly]
        out[disc] = np.hypot(p[disc, 0] - dd[:, 0], p[disc, 1] - dd[:, 1]) - dd[:, 2]
    box = np.flatnonzero(o >= npoly + nd)
    if box.size:
        bb = geo.boxes[o[box] - npoly - nd]
        q = np.stack([np.maximum(bb[:, 0] - p[box, 0], p[box, 0] - bb[:, 2]),
                      np.maximum(bb[:, 1] - p[box, 1], p[box, 1] - bb[:, 3])], axis=1)
        out[box] = np.hypot(*np.maximum(q, 0.0).T) + np.minimum(q.max(axis=1), 0.0)
    return out


def nearest_owner(points: FloatArray, arena: Arena) -> tuple[FloatArray, IntArray]:
    """(signed distance (K,) [m], owner (K,)) of each point's nearest obstacle (inf, −1 for none)."""
    geo = arena.geometry
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    n_own = geo.owner_bounds.shape[0]
    if n_own == 0 or p.shape[0] == 0:
        return np.full(p.shape[0], np.inf), np.full(p.shape[0], -1, dtype=np.int64)
    k = np.repeat(np.arange(p.shape[0]), n_own)
    o = np.tile(np.arange(n_own), p.shape[0])
    sd = signed_distance(p[k], geo, o).reshape(p.shape[0], n_own)
    best = np.argmin(sd, axis=1)
    return sd[np.arange(p.shape[0]), best], best.astype(np.int64)


# ---- arcs against the arena ------------------------------------------------------------------

def candidate_pairs(arcs: Arcs, margin: FloatArray, geo: ArenaGeometry) -> tuple[IntArray, IntArray]:
    """(arc, owner) pairs whose bounding boxes, the arc's grown by ``margin`` (K,), overlap."""
    ob = geo.owner_bounds
    if ob.shape[0] == 0 or len(arcs) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    ab = arcs.bounds()
    ab = ab + np.stack([-margin, -margin, margin, margin], axis=1)
    ks, os_ = [], []
    step = max(1, CHUNK // ob.shape[0])
    for i in range(0, ab.shape[0], step):
        a = ab[i:i + step]
        hit = (a[:, None, 0] <= ob[None, :, 2]) & (a[:, None, 2] >= ob[None, :, 0]) & \
              (a[:, None, 1] <= ob[None, :, 3]) & (a[:, None, 3] >= ob[None, :, 1])
        k, o = np.nonzero(hit)
        ks.append(k + i)
        os_.append(o)
    return np.concatenate(ks).astype(np.int64), np.concatenate(os_).astype(np.int64)


def pair_distance(arcs: Arcs, geo: ArenaGeometry, k: IntArray, o: IntArray) -> FloatArray:
    """Exact distance [m] of arc ``k[i]`` from owner ``o[i]`` (0 where it enters it)."""
    out = np.empty(k.size)
    npoly, nd = geo.n_polygons, geo.n_discs
    a = arcs
    poly = np.flatnonzero(o < npoly)
    if poly.size:
        kp, op = k[poly], o[poly]
        counts = geo.poly_edges[op + 1] - geo.poly_edges[op]
        rep = np.repeat(np.arange(poly.size), counts)
        starts = np.cumsum(counts) - counts
        e = geo.edges[np.repeat(geo.poly_edges[op] - starts, counts) + np.arange(rep.size)]
        kk = kp[rep]
        dist = arc_segment_distance(a.center[kk], a.radius[kk], a.start[kk], a.sweep[kk], e[:, 0], e[:, 1])
        dmin = np.minimum.reduceat(dist, starts)
        p0 = _arc_point(a.center[kk], a.radius[kk], a.start[kk])
        odd = np.add.reduceat(_crossings(p0, e[:, 0], e[:, 1]).astype(np.int64), starts) % 2 == 1
        out[poly] = np.where(odd, 0.0, dmin)
    disc = np.flatnonzero((o >= npoly) & (o < npoly + nd))
    if disc.size:
        kd, dd = k[disc], geo.discs[o[disc] - npoly]
        out[disc] = arc_disc_distance(a.center[kd], a.radius[kd], a.start[kd], a.sweep[kd], dd[:, :2], dd[:, 2])
    box = np.flatnonzero(o >= npoly + nd)
    if box.size:
        kb = k[box]
        out[box] = arc_box_distance(a.center[kb], a.radius[kb], a.start[kb], a.sweep[kb],
                                    geo.boxes[o[box] - npoly - nd])
    return out


def arc_clearance(arcs: Arcs, arena: Arena) -> tuple[FloatArray, IntArray]:
    """(distance (K,) [m], owner (K,)): each arc's exact least distance from the arena (0 where it
    enters an obstacle; inf and −1 for an empty arena). Owners: ``ArenaGeometry`` numbering."""
    geo = arena.geometry
    n_own = geo.owner_bounds.shape[0]
    d = np.full(len(arcs), np.inf)
    who = np.full(len(arcs), -1, dtype=np.int64)
    if n_own == 0 or len(arcs) == 0:
        return d, who
    k = np.repeat(np.arange(len(arcs)), n_own)
    o = np.tile(np.arange(n_own), len(arcs))
    dist = pair_distance(arcs, geo, k, o).reshape(len(arcs), n_own)
    who = np.argmin(dist, axis=1).astype(np.int64)
    return dist[np.arange(len(arcs)), who], who


def _line_angles(c: FloatArray, r: float, p: FloatArray, n: FloatArray) -> FloatArray:
    """Angles β where c + r (cos β, sin β) lies on the lines through ``p`` (m, 2) with unit normals ``n``."""
    h = -np.einsum("ij,ij->i", c[None, :] - p, n) / r     # cos(β − ψ)
    psi = np.arctan2(n[:, 1], n[:, 0])
    ok = np.abs(h) <= 1.0 + 1e-9
    dev = np.arccos(np.clip(h[ok], -1.0, 1.0))
    return np.concatenate([psi[ok] + dev, psi[ok] - dev])


def _circle_angles(c: FloatArray, r: float, o: FloatArray, rho: FloatArray) -> FloatArray:
    """Angles β where c + r (cos β, sin β) lies on the circles of centres ``o`` (m, 2), radii ``rho``."""
    v = o - c[None, :]
    d = np.hypot(v[:, 0], v[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_dev = (d * d + r * r - rho * rho) / (2.0 * d * r)
    ok = (d > 0) & (np.abs(cos_dev) <= 1.0 + 1e-9)
    theta = np.arctan2(v[ok, 1], v[ok, 0])
    dev = np.arccos(np.clip(cos_dev[ok], -1.0, 1.0))
    return np.concatenate([theta + dev, theta - dev])


def _owner_crossings(c: FloatArray, r: float, body: float, geo: ArenaGeometry, owner: int) -> FloatArray:
    """Angles where the circle (c, r) crosses the boundary of ``owner`` grown by ``body``."""
    npoly, nd = geo.n_polygons, geo.n_discs
    if npoly <= owner < npoly + nd:
        x, y, rad = geo.discs[owner - npoly]
        return _circle_angles(c, r, np.array([[x, y]]), np.array([rad + body]))
    if owner < npoly:
        e = geo.edges[geo.poly_edges[owner]:geo.poly_edges[owner + 1]]
    else:
        e = np.stack(_box_edges(geo.boxes[owner - npoly - nd]), axis=1)  # (4, 2, 2)
    u = e[:, 1] - e[:, 0]
    length = np.hypot(u[:, 0], u[:, 1])
    keep = length > 0
    e, u, length = e[keep], u[keep], length[keep]
    n = np.stack([u[:, 1], -u[:, 0]], axis=1) / length[:, None]
    parts = [_line_angles(c, r, e[:, 0] + body * n, n), _line_angles(c, r, e[:, 0] - body * n, n)]
    if body > 0:
        parts.append(_circle_angles(c, r, e[:, 0], np.full(e.shape[0], body)))
    return np.concatenate(parts)


def pair_contact(arcs: Arcs, i: int, owner: int, body: float, geo: ArenaGeometry, tol: float) -> float | None:
    """The turn δ [rad] ≥ 0 along arc ``i`` where the disc of radius ``body`` first overlaps
    ``owner`` deeper than ``tol`` [m], or None (module docstring: exact crossings, one signed
    distance per piece)."""
    c, r = arcs.center[i], float(arcs.radius[i])
    sweep = float(arcs.sweep[i])
    length = min(abs(sweep), TWO_PI)
    o = np.array([owner])
    if r <= 0 or length <= 0:
        sd = signed_distance(_arc_point(c, np.array(r), arcs.start[i])[None, :], geo, o)[0]
        return 0.0 if sd - body < -tol else None
    beta = _owner_crossings(c, r, body, geo, owner)
    sgn = 1.0 if sweep > 0 else -1.0
    delta = np.mod(sgn * (beta - float(arcs.start[i])), TWO_PI)
    cuts = np.unique(np.concatenate([[0.0, length], delta[delta < length]]))
    mids = 0.5 * (cuts[:-1] + cuts[1:])
    pts = c[None, :] + r * np.stack([np.cos(arcs.start[i] + sgn * mids), np.sin(arcs.start[i] + sgn * mids)], axis=1)
    bad = np.flatnonzero(signed_distance(pts, geo, np.full(mids.size, owner)) - body < -tol)
    return float(cuts[bad[0]]) if bad.size else None


@dataclass(frozen=True)
class Contact:
    """Arc ``arc`` first touches owner ``owner`` after turning ``delta`` [rad], at time ``time`` [s]
    (given per-arc start times and rates), at ``point`` (the robot's centre), ``label`` naming it;
    ``clearance`` [m] is the arc's exact least distance from that owner."""

    arc: int
    owner: int
    delta: float
    time: float
    point: tuple[float, float]
    label: str
    clearance: float


def scene_tol(arcs: Arcs, arena: Arena) -> float:
    """``CONTACT_RTOL`` times the scene's scale: 1 m, the largest coordinate, radius or extent."""
    b = arena.bounds()
    big = [1.0, float(np.max(np.abs(arcs.center), initial=0.0)), float(np.max(arcs.radius, initial=0.0))]
    if b is not None:
        big.append(max(abs(v) for v in b))
    return CONTACT_RTOL * max(big)


def near_pairs(arcs: Arcs, body: FloatArray, geo: ArenaGeometry, tol: float) -> tuple[IntArray, IntArray, FloatArray]:
    """(arc, owner, exact distance) of the pairs that may overlap: the arc comes nearer than its
    body radius (less ``tol``), or touches the owner (a point robot may cross into it)."""
    k, o = candidate_pairs(arcs, body + tol, geo)
    d = pair_distance(arcs, geo, k, o)
    near = (d < body[k] - tol) | (d <= tol)
    return k[near], o[near], d[near]


def arc_contacts(arcs: Arcs, body: FloatArray | float, arena: Arena, tol: float | None = None
                 ) -> tuple[FloatArray, IntArray]:
    """Every arc's own first contact: (turn δ (K,) [rad] to it, NaN for none; owner (K,), −1 for
    none) — what a simulator stepping every robot needs (``owner_label`` names the owner)."""
    geo = arena.geometry
    n = len(arcs)
    body = np.broadcast_to(np.asarray(body, dtype=float), (n,))
    tol = scene_tol(arcs, arena) if tol is None else tol
    delta, owner = np.full(n, np.nan), np.full(n, -1, dtype=np.int64)
    for i, own in zip(*near_pairs(arcs, body, geo, tol)[:2], strict=True):
        dl = pair_contact(arcs, int(i), int(own), float(body[i]), geo, tol)
        if dl is not None and not dl >= delta[i]:  # (NaN: none yet)
            delta[i], owner[i] = dl, own
    return delta, owner


def first_contact_of(arcs: Arcs, body: FloatArray, arena: Arena, t0: FloatArray | None = None,
                     rate: FloatArray | None = None, tol: float | None = None) -> Contact | None:
    """The earliest contact among ``arcs`` (arc k starts at ``t0[k]`` [s] and turns at ``rate[k]``
    [rad/s]; without them the order is the arcs' and time the turn), or None: every disc
    (``body`` (K,) [m]) stays clear along its whole arc."""
    geo = arena.geometry
    n = len(arcs)
    body = np.broadcast_to(np.asarray(body, dtype=float), (n,))
    t0 = np.arange(n, dtype=float) if t0 is None else np.asarray(t0, dtype=float)
    rate = np.ones(n) if rate is None else np.abs(np.asarray(rate, dtype=float))
    tol = scene_tol(arcs, arena) if tol is None else tol
    k, o, d = near_pairs(arcs, body, geo, tol)
    best: Contact | None = None
    for j in np.argsort(t0[k], kind="stable"):
        i, own = int(k[j]), int(o[j])
        if best is not None and t0[i] > best.time:
            break
        delta = pair_contact(arcs, i, own, float(body[i]), geo, tol)
        if delta is None:
            continue
        t = float(t0[i] + (delta / rate[i] if rate[i] > 0 else 0.0))
        if best is None or t < best.time:
            p = arcs.at(np.full(n, delta))[i]
            best = Contact(i, own, delta, t, (float(p[0]), float(p[1])), owner_label(arena, own, p), float(d[j]))
    return best


def owner_label(arena: Arena, owner: int, point: FloatArray) -> str:
    """What ``owner`` is called in messages: the obstacle's label, or the map cell nearest ``point``."""
    geo = arena.geometry
    if owner < len(geo.labels):
        return geo.labels[owner]
    grid = arena.grid
    assert grid is not None
    bx0, by0, bx1, by1 = geo.boxes[owner - len(geo.labels)]
    half = 0.5 * grid.resolution
    x = min(max(float(point[0]), bx0 + half), bx1 - half)
    y = min(max(float(point[1]), by0 + half), by1 - half)
    row, col = grid.cell_at(x, y)
    return f"map cell (row {row}, column {col})"


def first_contact(state: FloatArray, radius: float, omega_signed: float, duration: float, body_radius: float,
                  arena: Arena) -> tuple[float, str] | None:
    """(t [s], label): the first time in [0, ``duration``] that a robot at ``state`` (x, y, α) on
    radius R turning at ``omega_signed`` [rad/s] (0: at rest) touches an obstacle with its disc of
    ``body_radius`` [m]; None if it stays clear (a graze shallower than ``CONTACT_RTOL`` × scale
    is not a touch)."""
    arcs = Arcs.of_states(np.asarray(state, dtype=float).reshape(1, 3), np.array([float(radius)]),
                          np.array([float(omega_signed) * float(duration)]))
    c = first_contact_of(arcs, np.array([float(body_radius)]), arena, np.zeros(1), np.array([omega_signed]))
    return None if c is None else (c.time, c.label)
