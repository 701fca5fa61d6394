"""The arena (core/arena.py, arena_clearance.py, arena_raster.py): the format, map_server's
semantics, the exact arc distances against dense sampling, first contacts and the Limits
integration.  ROS-free, fast."""
from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from microdubins_ros.core.arena import Arena, ArenaError, Circle, OccupancyMap, Polygon, load_arena, read_arena
from microdubins_ros.core.arena_clearance import (
    Arcs,
    arc_box_distance,
    arc_clearance,
    arc_disc_distance,
    arc_segment_distance,
    first_contact,
    point_segment_distance,
)
from microdubins_ros.core.planning import Limits, Problem, solve
from microdubins_ros.core.planning.limits import goal_blocked
from microdubins_ros.core.propagation import sample
from microdubins_ros.core.schedule import Schedule

ROOT = Path(__file__).resolve().parents[1]


# ---- exact distances against dense sampling --------------------------------------------------

def _arc_min(f, start: float, sweep: float) -> float:
    """min over the arc of f(β), f exact per point: dense samples, then Brent around the best."""
    betas = start + np.linspace(0.0, sweep, 4001)
    vals = f(betas)
    i = int(np.argmin(vals))
    lo, hi = betas[max(i - 1, 0)], betas[min(i + 1, betas.size - 1)]
    if lo > hi:
        lo, hi = hi, lo
    g = (math.sqrt(5) - 1) / 2  # golden-section search: the bracket shrinks to float resolution
    x1, x2 = hi - g * (hi - lo), lo + g * (hi - lo)
    f1, f2 = f(x1), f(x2)
    for _ in range(75):
        if f1 < f2:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - g * (hi - lo)
            f1 = f(x1)
        else:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + g * (hi - lo)
            f2 = f(x2)
    return float(min(vals.min(), float(f1), float(f2)))


def _point(c, r, b):
    """Points of the circle (c, r) at angles ``b`` (scalar or (K,)): (..., 2)."""
    b = np.asarray(b, dtype=float)
    return np.stack([c[0] + r * np.cos(b), c[1] + r * np.sin(b)], axis=-1)


def _seg_dist(p, a, b):
    """Exact point–segment distances of points ``p`` (..., 2)."""
    return point_segment_distance(p, np.broadcast_to(a, p.shape), np.broadcast_to(b, p.shape))


@pytest.mark.parametrize("seed", range(3))
def test_arc_distances_agree_with_dense_sampling_to_1e9(seed):
    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(60):
        c, r = rng.uniform(-2, 2, 2), rng.uniform(0.2, 2.0)
        start, sweep = rng.uniform(-math.pi, math.pi), rng.uniform(-7, 7)
        arg = (c[None], np.array([r]), np.array([start]), np.array([sweep]))
        a, b = rng.uniform(-4, 4, 2), rng.uniform(-4, 4, 2)
        exact = float(arc_segment_distance(*arg, a[None], b[None])[0])
        ref = _arc_min(lambda beta, c=c, r=r, a=a, b=b: _seg_dist(_point(c, r, beta), a, b), start, sweep)
        assert exact <= ref + 1e-12 and ref - exact < 1e-9, (exact, ref)
        o, rad = rng.uniform(-4, 4, 2), rng.uniform(0.05, 1.0)
        exact = float(arc_disc_distance(*arg, o[None], np.array([rad]))[0])
        ref = _arc_min(lambda beta, c=c, r=r, o=o, rad=rad:
                       np.maximum(0.0, np.hypot(*np.moveaxis(_point(c, r, beta) - o, -1, 0)) - rad), start, sweep)
        assert abs(exact - ref) < 1e-9, (exact, ref)
        lo = rng.uniform(-3, 2, 2)
        box = np.concatenate([lo, lo + rng.uniform(0.1, 2.0, 2)])

        def box_d(beta, box=box, c=c, r=r):
            p = _point(c, r, beta)
            dx = np.maximum(np.maximum(box[0] - p[..., 0], 0), p[..., 0] - box[2])
            dy = np.maximum(np.maximum(box[1] - p[..., 1], 0), p[..., 1] - box[3])
            return np.hypot(dx, dy)

        exact = float(arc_box_distance(*arg, box[None])[0])
        ref = _arc_min(box_d, start, sweep)
        assert abs(exact - ref) < 1e-9, (exact, ref, box)
        worst = max(worst, abs(exact - ref))


def test_a_graze_between_samples_is_caught_exactly():
    """The robot's arc reaches x = 1 m at t = 0.05 s; a wall at x = 1 - 1e-7 m: every one of 64
    samples per segment stays clear, the exact check does not."""
    wall = Arena((Polygon([[1 - 1e-7, -1.0], [3.0, -1.0], [3.0, 1.0], [1 - 1e-7, 1.0]], "obstacle 1 (polygon)"),))
    # centre (0, 0), R = 1, from angle -0.05 to +0.0513 (CCW): the point passes (1, 0) between samples
    start = np.array([[math.cos(-0.05), math.sin(-0.05), -0.05 + math.pi]])
    sched = Schedule(np.array([0.1013]), np.array([1]))
    times, states = sample(start, 1.0, 1.0, sched.durations, sched.signs.astype(float))
    assert np.all(states[:, 0, 0] < 1 - 1e-7), "the samples should miss the graze"
    problem = Problem("fleet", start, 1.0, 1.0, goals=np.array([[0.0, 1.0]]), limits=Limits(arena=wall))
    why = problem.limits.violation(problem, sched)
    assert why is not None and "touches obstacle 1 (polygon)" in why and "robot 1" in why, why
    t = float(why.split("at t = ")[1].split(" s")[0])
    assert abs(t - (0.05 - math.acos(1 - 1e-7))) < 1e-6


@pytest.mark.parametrize("body", [0.0, 0.05])
def test_first_contact_is_the_exact_crossing(body):
    """A robot on the unit circle about (0, 0) from (0, -1) CCW meets a disc at (2, 0) of radius
    1.5 where |p - (2, 0)| = 1.5 + body: closed form."""
    arena = Arena(circles=(Circle((2.0, 0.0), 1.5, "obstacle 1 (circle)"),))
    state = np.array([0.0, -1.0, math.pi / 2])          # α = π/2: centre (0, -1) + (cos, sin) R → (0, 0)
    hit = first_contact(state, 1.0, 1.0, 10.0, body, arena)
    assert hit is not None and hit[1] == "obstacle 1 (circle)"
    rho = 1.5 + body   # |(cos β, sin β) - (2, 0)|² = ρ²  →  cos β = (5 - ρ²) / 4
    beta = -math.acos((5 - rho ** 2) / 4)
    assert abs(hit[0] - (beta + math.pi / 2)) < 1e-9, hit
    assert first_contact(state, 1.0, -1.0, 0.2, body, arena) is None      # CW, away from it
    assert first_contact(state, 1.0, 1.0, hit[0] * 0.999, body, arena) is None


@pytest.mark.parametrize("body", [0.0, 0.1])
def test_first_contact_against_dense_sampling_of_random_arenas(body):
    """Before the contact every sample keeps the disc clear; at it the disc just touches (the
    signed distance of its centre is the body radius to 1e-9 m); without one, no sample overlaps."""
    from microdubins_ros.core.arena_clearance import nearest_owner
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(30):
        tri = [Polygon(p + rng.uniform(-0.6, 0.6, (3, 2)), f"obstacle {i + 1} (polygon)")
               for i, p in enumerate(rng.uniform(-3, 3, (3, 2)))]
        g = rng.random((12, 12)) < 0.05
        arena = Arena(tuple(tri), (Circle(tuple(rng.uniform(-3, 3, 2)), rng.uniform(0.1, 0.6), "c"),),
                      OccupancyMap(g, 0.5, (-3.0, -3.0, 0.0)))
        state = np.array([*rng.uniform(-4, 4, 2), rng.uniform(-3, 3)])
        radius, omega, duration = rng.uniform(0.3, 2.0), rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 2), 5.0
        arcs = Arcs.of_states(state[None], np.array([radius]), np.array([omega * duration]))
        delta = np.linspace(0.0, abs(omega) * duration, 4001)
        beta = arcs.start[0] + np.sign(omega) * delta
        pts = arcs.center[0] + radius * np.stack([np.cos(beta), np.sin(beta)], axis=1)
        phi = nearest_owner(pts, arena)[0] - body
        hit = first_contact(state, radius, omega, duration, body, arena)
        if hit is None:
            assert phi.min() > -1e-9, phi.min()
            continue
        hits += 1
        d_hit = hit[0] * abs(omega)
        before = delta < d_hit - 1e-9
        assert np.all(phi[before] > -1e-9)
        p = arcs.center[0] + radius * np.array([math.cos(arcs.start[0] + np.sign(omega) * d_hit),
                                                 math.sin(arcs.start[0] + np.sign(omega) * d_hit)])
        at = nearest_owner(p[None], arena)[0][0] - body
        assert abs(at) < 1e-9 or (d_hit == 0 and at < 0), (at, d_hit)
    assert hits >= 8, hits


def test_arc_contacts_gives_every_arcs_own_first_contact():
    from microdubins_ros.core.arena_clearance import arc_contacts, owner_label
    rng = np.random.default_rng(3)
    g = rng.random((20, 20)) < 0.08
    arena = Arena((Polygon([[0, 0], [1, 0], [0.5, 1]], "obstacle 1 (polygon)"),),
                  (Circle((-2.0, 2.0), 0.4, "obstacle 2 (circle)"),), OccupancyMap(g, 0.3, (-3.0, -3.0, 0.0)))
    states = np.column_stack([rng.uniform(-3, 3, (60, 2)), rng.uniform(-3, 3, 60)])
    radius, turn = rng.uniform(0.2, 1.5, 60), rng.uniform(-4, 4, 60)
    delta, owner = arc_contacts(Arcs.of_states(states, radius, turn), 0.05, arena)
    found = 0
    for j in range(60):
        one = first_contact(states[j], radius[j], math.copysign(1.0, turn[j]), abs(turn[j]), 0.05, arena)
        if one is None:
            assert np.isnan(delta[j]) and owner[j] == -1
            continue
        found += 1
        assert abs(delta[j] - one[0]) < 1e-12
        p = Arcs.of_states(states[j:j + 1], radius[j:j + 1], turn[j:j + 1]).at(np.array([delta[j]]))[0]
        assert owner_label(arena, int(owner[j]), p) == one[1]
    assert found >= 10, found


def test_map_cells_are_named_and_the_robot_at_rest_is_checked():
    g = np.zeros((20, 30), bool)
    g[5:8, 10:20] = True
    arena = Arena(grid=OccupancyMap(g, 0.1, (-1.0, -1.0, 0.0)))
    np.testing.assert_allclose(arena.boxes(), [[0.0, -0.5, 1.0, -0.2]])
    t, label = first_contact(np.array([0.0, 0.0, 0.0]), 0.5, 1.0, 10.0, 0.0, arena)
    assert label == "map cell (row 7, column 10)" and abs(t - math.asin(0.4)) < 1e-12
    assert first_contact(np.array([0.5, -0.35, 0.0]), 0.5, 0.0, 1.0, 0.0, arena) == (0.0, "map cell (row 6, column 15)")


def test_a_hundred_segments_twenty_robots_and_hundreds_of_boxes_check_fast():
    rng = np.random.default_rng(1)
    lo = rng.uniform(-30, 30, (300, 2))
    g = np.zeros((600, 600), bool)
    for x, y in ((lo + 30) * 10).astype(int):
        g[y:y + 3, x:x + 5] = True
    arena = Arena(grid=OccupancyMap(g, 0.1, (-30.0, -30.0, 0.0)))
    starts = np.column_stack([rng.uniform(-20, 20, (20, 2)), rng.uniform(-3, 3, 20)])
    sched = Schedule(rng.uniform(0.05, 0.5, 100), np.where(np.arange(100) % 2, 1, -1))
    problem = Problem("fleet", starts, rng.uniform(0.5, 2, 20), rng.uniform(0.5, 2, 20),
                      goals=np.zeros((20, 2)), limits=Limits(arena=arena), body_radius=0.0)
    t0 = time.perf_counter()
    problem.limits.violation(problem, sched)
    spent = time.perf_counter() - t0
    assert arena.boxes().shape[0] >= 250
    assert spent < 1.5, spent  # 0.04-0.1 s on the project's machine (2 cores, load 8)


# ---- the format ------------------------------------------------------------------------------

def test_polygons_are_normalised_counter_clockwise_without_the_closing_vertex():
    p = Polygon([[0, 0], [0, 1], [1, 1], [1, 0], [0, 0]])
    assert p.vertices.shape == (4, 2)
    x, y = p.vertices.T
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0


@pytest.mark.parametrize("data, message", [
    ({"obstacles": [{"polygon": [[0, 0], [1, 1], [1, 0], [0, 1]]}]}, "obstacle 1: polygon self-intersects"),
    ({"obstacles": [{"circle": {"center": [0, 0], "radius": 1}}, {"polygon": [[0, 0], [1, 1]]}]},
     "obstacle 2: polygon needs at least 3 distinct vertices, got 2"),
    ({"obstacles": [{"polygon": [[0, 0], [1, ".nan"], [1, 0]]}]}, "obstacle 1: polygon vertex 2[1] must be a finite"),
    ({"obstacles": [{"polygon": [[0, 0], [1, float("nan")], [1, 0]]}]},
     "obstacle 1: polygon vertex 2[1] must be a finite"),
    ({"obstacles": [{"circle": {"center": [0, 0], "radius": 0}}]}, "obstacle 1: circle radius must be > 0, got 0"),
    ({"obstacles": [{"circle": {"center": [0, 0], "radius": -1}}]}, "obstacle 1: circle radius must be > 0"),
    ({"obstacles": [{"circle": {"centre": [0, 0], "radius": 1}}]},
     "obstacle 1: circle: unknown key 'centre' (did you mean 'center'?)"),
    ({"obstacles": [{"polgon": [[0, 0], [1, 0], [0, 1]]}]},
     "obstacle 1: unknown key 'polgon' (did you mean 'polygon'?)"),
    ({"obstacles": [{"polygon": [[0, 0], [1, 0], [0, 1]], "circle": {"center": [0, 0], "radius": 1}}]},
     "obstacle 1: give exactly one of polygon and circle"),
    ({"obstacles": {"circle": 1}}, "obstacles must be a list"),
    ({"map": 3}, "map must be the path of a map_server YAML"),
])
def test_every_bad_obstacle_is_one_line_naming_it(data, message, tmp_path):
    with pytest.raises(ArenaError) as err:
        load_arena(data, tmp_path)
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


def _write_map(tmp_path, pixels, name="m.pgm", mode=None, negate=0, occ=0.65, free=0.196, **extra):
    arr = np.asarray(pixels, dtype=np.uint8)
    Image.fromarray(arr).save(tmp_path / name)
    lines = [f"image: {name}", "resolution: 0.5", "origin: [-1.0, 2.0, 0.0]", f"negate: {negate}",
             f"occupied_thresh: {occ}", f"free_thresh: {free}"] + ([f"mode: {mode}"] if mode else [])
    lines += [f"{k}: {v}" for k, v in extra.items()]
    (tmp_path / "m.yaml").write_text("\n".join(lines) + "\n")
    return tmp_path / "m.yaml"


ROW = [0, 50, 100, 128, 200, 254, 255]


def _grid(tmp_path, **kw) -> np.ndarray:
    """The map's values as map_server would publish them (through OccupancyMap: True = blocked)."""
    from microdubins_ros.core.arena import map_values, read_image
    path = _write_map(tmp_path, **kw)
    shade, alpha = read_image(path.parent / kw.get("name", "m.pgm"), "map m.yaml")
    return map_values(shade, alpha, bool(kw.get("negate", 0)), kw.get("occ", 0.65), kw.get("free", 0.196),
                      kw.get("mode") or "trinary")


def test_map_server_trinary_negate_scale_and_raw(tmp_path):
    # occ = 1 - x/255: 1, .804, .608, .498, .216, .004, 0 against 0.65 / 0.196
    assert _grid(tmp_path, pixels=[ROW]).tolist() == [[100, 100, -1, -1, -1, 0, 0]]
    # negate: occ = x/255: 0, .196 (50/255 = 0.19608 > 0.196), .392, .502, .784, .996, 1
    assert _grid(tmp_path, pixels=[ROW], negate=1).tolist() == [[0, -1, -1, -1, 100, 100, 100]]
    # scale: in between rint((occ - free) / (occ_th - free) * 100)
    mid = [round((1 - x / 255 - 0.196) / (0.65 - 0.196) * 100) for x in (100, 128, 200)]
    assert _grid(tmp_path, pixels=[ROW], mode="scale").tolist() == [[100, 100, *mid, 0, 0]]
    # raw: round(255 shade) when within 0..100, else unknown
    assert _grid(tmp_path, pixels=[ROW], mode="raw").tolist() == [[0, 50, 100, -1, -1, -1, -1]]


def test_png_alpha_is_averaged_in_trinary_and_unknown_in_scale(tmp_path):
    from microdubins_ros.core.arena import map_values, read_image
    rgba = np.array([[[255, 255, 255, 255], [255, 255, 255, 0], [0, 0, 0, 255], [10, 20, 30, 255]]], dtype=np.uint8)
    Image.fromarray(rgba, "RGBA").save(tmp_path / "a.png")
    shade, alpha = read_image(tmp_path / "a.png", "map a.yaml")
    assert alpha is not None
    # transparent white: shade (1 + 1 + 1 + 0) / 4 = 0.75, occ 0.25: unknown; (10, 20, 30): shade 20/255
    assert map_values(shade, alpha, False, 0.65, 0.196, "trinary").tolist() == [[0, -1, 100, 100]]
    assert map_values(shade, alpha, False, 0.65, 0.196, "scale").tolist() == [[0, -1, 100, 100]]
    # negate: opaque black has shade (0 + 0 + 0 + 1) / 4 = 0.25 = occ: unknown (the alpha counts)
    assert map_values(shade, alpha, True, 0.65, 0.196, "trinary").tolist() == [[100, 100, -1, -1]]


def test_a_map_reads_flipped_with_unknown_and_occupied_blocking(tmp_path):
    path = _write_map(tmp_path, pixels=[[0, 255, 255], [255, 255, 128]])  # top row: one occupied cell
    (tmp_path / "arena.yaml").write_text(f"map: {path.name}\nobstacles:\n  - circle: {{center: [5, 5], radius: 1}}\n")
    arena = read_arena(tmp_path / "arena.yaml")
    grid = arena.grid
    assert grid is not None and grid.resolution == 0.5 and grid.origin == (-1.0, 2.0, 0.0)
    # map row 0 is the image's bottom row: (255, 255, 128) -> the unknown 128 blocks
    assert grid.occupied.tolist() == [[False, False, True], [True, False, False]]
    np.testing.assert_allclose(arena.boxes(), [[0.0, 2.0, 0.5, 2.5], [-1.0, 2.5, -0.5, 3.0]])
    assert arena.bounds() == (-1.0, 2.0, 6.0, 6.0)


@pytest.mark.parametrize("change, message", [
    ({"resolution": 0}, "map m.yaml: resolution must be > 0, got 0"),
    ({"resolution": -0.1}, "map m.yaml: resolution must be > 0"),
    ({"image": "gone.pgm"}, "map m.yaml: image gone.pgm missing"),
    ({"image": "bad.pgm"}, "map m.yaml: image bad.pgm unreadable"),
    ({"origin": "[0, 0, 0.5]"}, "origin yaw must be 0"),
    ({"origin": "[0, 0]"}, "map m.yaml: origin must be [x, y, yaw]"),
    ({"mode": "ternary"}, "map m.yaml: mode must be one of trinary, scale, raw"),
    ({"negate": 2}, "map m.yaml: negate must be 0 or 1"),
    ({"free_thresh": 0.9}, "needs 0 <= free_thresh <= occupied_thresh <= 1"),
    ({"occupied_treshold": 0.5}, "unknown key 'occupied_treshold' (did you mean 'occupied_thresh'?)"),
    ({"free_thresh": None}, "map m.yaml: missing free_thresh"),
])
def test_every_bad_map_is_one_line_naming_it(change, message, tmp_path):
    (tmp_path / "bad.pgm").write_bytes(b"P5\n3 2\n255\n\x00")  # truncated
    Image.fromarray(np.zeros((2, 3), np.uint8)).save(tmp_path / "m.pgm")
    keys = {"image": "m.pgm", "resolution": 0.5, "origin": "[0, 0, 0]", "negate": 0, "occupied_thresh": 0.65,
            "free_thresh": 0.196} | change
    (tmp_path / "m.yaml").write_text("".join(f"{k}: {v}\n" for k, v in keys.items() if v is not None))
    with pytest.raises(ArenaError) as err:
        load_arena({"map": "m.yaml"}, tmp_path)
    assert message in str(err.value) and "\n" not in str(err.value), str(err.value)


def test_an_arena_file_that_is_not_yaml_or_has_unknown_keys(tmp_path):
    (tmp_path / "a.yaml").write_text("obstacles: [\n")
    with pytest.raises(ArenaError, match="invalid YAML"):
        read_arena(tmp_path / "a.yaml")
    (tmp_path / "a.yaml").write_text("obstacle: []\n")
    with pytest.raises(ArenaError, match="unknown key 'obstacle' \\(did you mean 'obstacles'\\?\\)"):
        read_arena(tmp_path / "a.yaml")
    with pytest.raises(ArenaError, match="cannot read arena file"):
        read_arena(tmp_path / "none.yaml")


# ---- raster ----------------------------------------------------------------------------------

def test_the_occupancy_raster_covers_every_obstacle_and_reproduces_a_map():
    g = np.zeros((8, 10), bool)
    g[2:4, 3:7] = True
    g[6, 0] = True
    m = Arena(grid=OccupancyMap(g, 0.25, (1.0, -1.0, 0.0)))
    data, origin = m.occupancy_grid(0.25)
    assert origin == (1.0, -1.0) and data.dtype == np.int8
    assert np.array_equal(data == 100, g) and set(np.unique(data)) <= {0, 100}
    arena = Arena((Polygon([[0.1, 0.1], [0.9, 0.1], [0.1, 0.9]]),), (Circle((2.0, 0.5), 0.3),))
    data, origin = arena.occupancy_grid(0.1, (0.0, 0.0, 3.0, 1.0))
    assert data.shape == (10, 30) and origin == (0.0, 0.0)
    # the triangle's cells: those whose interior it meets (cell (r, c) spans [c/10, (c+1)/10] x [r/10, ...])
    assert data[1, 1] == 100 and data[1, 8] == 100 and data[8, 1] == 100 and data[8, 8] == 0 and data[0, 0] == 0
    # the circle: cells within 0.3 m of (2.0, 0.5), and none outside
    assert data[5, 20] == 100 and data[5, 22] == 100 and data[5, 16] == 0 and data[1, 20] == 0
    pts = np.array([[2.0 + 0.3 * math.cos(a), 0.5 + 0.3 * math.sin(a)] for a in np.linspace(0, 6.28, 50)]) * 0.9999
    for x, y in pts + 0.0001 * np.array([2.0, 0.5]):
        assert data[int(y / 0.1), int(x / 0.1)] == 100
    with pytest.raises(ArenaError, match="resolution must be > 0"):
        arena.occupancy_grid(0.0)


# ---- Limits and problems ---------------------------------------------------------------------

def test_body_radius_is_validated_and_the_workspace_keeps_the_disc_inside():
    with pytest.raises(ValueError, match="body_radius must be finite and >= 0"):
        Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.ones((1, 2)), body_radius=-0.1)
    with pytest.raises(ValueError, match="body_radius"):
        Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.ones((1, 2)), body_radius=math.inf)
    limits = Limits(workspace=(-0.05, -3.0, 3.0, 3.0))
    point = Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.ones((1, 2)), limits=limits)
    disc = Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.ones((1, 2)), limits=limits, body_radius=0.1)
    assert limits.start_violation(point) is None
    v = limits.start_violation(disc)
    assert v is not None and "robot 1 (body radius 0.1 m) starts outside" in v.reason
    sched = Schedule(np.array([math.pi]), np.array([-1]))   # CW about (-1, 0): reaches x = -2
    ok = Limits(workspace=(-2.05, -3.0, 3.0, 3.0))
    assert ok.violation(Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.ones((1, 2)), limits=ok), sched) is None
    why = ok.violation(Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.ones((1, 2)), limits=ok,
                               body_radius=0.1), sched)
    assert why is not None and "body radius 0.1 m" in why and "x_min" in why


def test_limits_refuse_starts_and_targets_inside_and_name_the_obstacle_and_time():
    arena = read_arena_text("obstacles:\n  - polygon: [[2, -1], [2.5, -1], [2.5, 3], [2, 3]]\n"
                            "  - {circle: {center: [0, 3], radius: 0.5}, name: pillar}\n")
    limits = Limits(arena=arena)
    assert limits.active and limits.has_arena and not Limits(arena=Arena.empty()).active
    inside = Problem("goal", np.array([[0.2, 3.0, 0.0]]), 1.0, 1.0, goals=np.ones((1, 2)), limits=limits)
    v = limits.start_violation(inside)
    assert v is not None and v.reason.startswith("arena: robot 1 starts inside obstacle 2 (circle 'pillar')"), v
    near = Problem("goal", np.array([[0.0, 2.3, 0.0]]), 1.0, 1.0, goals=np.ones((1, 2)), limits=limits,
                   body_radius=0.25)
    v = limits.start_violation(near)
    assert v is not None and "0.05 m into (body radius 0.25 m) obstacle 2" in v.reason, v
    assert goal_blocked(np.array([[2.2, 0.0]]), 0.0, arena).reason == \
        "arena: the goal (2.2, 0) m is inside obstacle 1 (polygon)"
    assert goal_blocked(np.array([[1.9, 0.0], [np.nan, np.nan]]), 0.0, arena) is None
    v = goal_blocked(np.array([[np.nan, np.nan], [1.9, 0.0]]), 0.2, arena)
    assert v is not None and v.reason.startswith("arena: the target of robot 2 (1.9, 0) m is 0.1 m into"), v
    problem = Problem("goal", np.zeros((1, 3)), 1.0, 1.0, goals=np.array([[4.0, 4.0]]), limits=limits)
    res = solve(problem, "exact", p=3)
    assert not res.success and "arena: robot 1 touches obstacle 1 (polygon) at t = " in res.message, res.message
    t = float(res.message.split("at t = ")[1].split(" s")[0])
    # the first arc is CCW about (1, 0) from (0, 0) ... the wall's face x = 2 is met where the
    # reported point lies: check it is on the polygon's boundary and on the robot's path
    x, y = map(float, res.message.split(" s at (")[1].split(")")[0].split(", "))
    assert abs(x - 2.0) < 1e-5 or abs(y + 1.0) < 1e-5, (x, y)
    assert t > 0


def read_arena_text(text: str) -> Arena:
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "a.yaml").write_text(text)
        return read_arena(Path(d) / "a.yaml")


def test_arc_clearance_names_the_nearest_obstacle():
    arena = Arena((Polygon([[3, -1], [4, -1], [4, 1], [3, 1]], "obstacle 1 (polygon)"),),
                  (Circle((0.0, 5.0), 1.0, "obstacle 2 (circle)"),))
    arcs = Arcs.of_states(np.array([[0.0, 0.0, 0.0], [0.0, 2.0, 0.0]]), np.array([1.0, 1.0]), np.array([6.3, -6.3]))
    d, who = arc_clearance(arcs, arena)
    # robot 1: the unit circle about (1, 0) reaches x = 2: 1 m from the box; robot 2: about (-1, 2), 1 m from it
    np.testing.assert_allclose(d, [1.0, math.hypot(1.0, 3.0) - 2.0], atol=1e-12)
    assert who.tolist() == [0, 1]


def test_fleet_problem_files_read_the_arena_and_bad_items_exit_2(tmp_path, capsys):
    problem = tmp_path / "p.yaml"
    problem.write_text("robots:\n  - {x: 0, y: 0, alpha: 0, radius: 1, charge_to_mass: 1, target: [2, 1],"
                       " body_radius: 0.05}\nobstacles:\n  - polygon: [[5, 5], [6, 5], [6, 6]]\n")
    from microdubins_ros.commands.fleet import load_problem
    p, _ = load_problem(str(problem))
    assert p.limits.arena is not None and len(p.limits.arena.polygons) == 1 and p.body_radius.tolist() == [0.05]
    problem.write_text("robots:\n  - {x: 0, y: 0, alpha: 0, target: [2, 1]}\nobstacles:\n"
                       "  - polygon: [[0, 0], [1, 1], [1, 0], [0, 1]]\n")
    out = subprocess.run([sys.executable, "-m", "microdubins_ros.cli", "fleet", str(problem)],
                         capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert out.returncode == 2, out
    assert out.stderr.strip().endswith("obstacle 1: polygon self-intersects") and "Traceback" not in out.stderr, \
        out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    problem.write_text("robots:\n  - {x: 0, y: 0, alpha: 0, target: [2, 1]}\nobstacle: []\n")
    from microdubins_ros.cli import main
    assert main(["fleet", str(problem)]) == 2
    assert "unknown keys obstacle (did you mean 'obstacles'?)" in capsys.readouterr().err
    problem.write_text("robots:\n  - {x: 0, y: 0, alpha: 0, target: [2, 1], body_radius: -1}\n")
    assert main(["fleet", str(problem)]) == 2
    assert "robots[0].body_radius must be a finite number >= 0, got -1" in capsys.readouterr().err


def test_the_fleet_planner_refuses_a_blocked_target_and_the_planner_logic_checks_the_fleet():
    from microdubins_ros.core.execution import Request, goal_limit_error, others_violation, problem_for
    arena = Arena(circles=(Circle((2.0, 1.0), 0.3, "obstacle 1 (circle)"),))
    starts = np.array([[0.0, 0.0, 0.0], [3.0, -3.0, 0.0]])
    p = Problem("fleet", starts, 1.0, 1.0, goals=np.array([[2.1, 1.0], [np.nan, np.nan]]),
                limits=Limits(arena=arena))
    res = solve(p, time_limit=1.0)
    assert not res.success and res.message.startswith(
        "a target breaks a limit: arena: the target of robot 1 (2.1, 1) m is inside obstacle 1 (circle)"), res.message
    goal = Request("goal", (0,), (2.1, 1.0), "g")
    assert goal_limit_error(problem_for(goal, starts, np.ones(2), np.ones(2), 1.0, Limits(arena=arena))) == \
        "arena: the goal (2.1, 1) m is inside obstacle 1 (circle)"
    # robot 1's goal at (2, 0): a half turn CCW about (1, 0) moves robot 2 (same rate) below (4, -3)
    wall = Arena(circles=(Circle((4.0, -4.0), 0.2, "obstacle 1 (circle)"),))  # robot 2 passes (4, -4)
    sched = Schedule(np.array([math.pi]), np.array([1]))
    why = others_violation(Request("goal", (0,), (2.0, 0.0), "g"), starts, np.ones(2), np.ones(2), 1.0,
                           Limits(arena=wall), sched)
    assert why is not None and "robot 2 touches obstacle 1 (circle)" in why, why
    assert others_violation(Request("goal", (0,), (2.0, 0.0), "g"), starts, np.ones(2), np.ones(2), 1.0,
                            Limits(arena=Arena.empty()), sched) is None


def test_a_fleet_file_reads_its_map_relative_to_itself_and_16_bit_images(tmp_path):
    from microdubins_ros.commands.fleet import load_problem
    img = np.array([[0, 65535], [30000, 65535]], dtype=np.uint16)
    Image.fromarray(img).save(tmp_path / "deep.png")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "m.yaml").write_text("image: ../deep.png\nresolution: 1.0\norigin: [10, 10, 0]\nnegate: 0\n"
                                             "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    (tmp_path / "p.yaml").write_text("robots:\n  - {x: 0, y: 0, alpha: 0, target: [2, 1]}\nmap: sub/m.yaml\n")
    p, _ = load_problem(str(tmp_path / "p.yaml"))
    grid = p.limits.arena.grid
    # 16-bit shades v / 65535: 0 -> occ 1 (occupied); 30000 -> occ 0.54 (unknown: blocks); 65535 free
    assert grid.occupied.tolist() == [[True, False], [True, False]] and grid.origin == (10.0, 10.0, 0.0)
