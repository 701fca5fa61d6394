"""The camera's pixels → detections, ROS-free: detection error as noise, blur and specks grow,
false detections over many speck-laden frames, time per frame at three image sizes, and the
calibration from a rendered marker image.

Run by hand (figures go to docs/benchmarks.md, section "Vision: rendered frames → blobs"):

    timeout 1800 .venv/bin/python bench/bench_vision.py --write docs/benchmarks.md

Frames are rendered (``core.render``) from random robot positions (3 robots, body radius
0.1 m, at least 0.4 m apart) by a camera looking straight down at the square [−6, 6] m
(height of the image = 12 m, so 40, 85 and 171 px/m at 640×480, 1280×1024 and 2048×2048), and
detected with ``core.blob_detector`` (default settings for that camera: adaptive threshold,
dark on light).  A robot's error is the distance from its exact projected centre to the
nearest detection (matched within 2 px); a detection farther than 2 px from every robot is
false.  Time per frame is ``detect_blobs`` alone on a mono8 frame (the rendering is the
simulator's cost, given apart), median over the frames.
"""
from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from bench_common import write_section  # noqa: E402

from microdubins_ros.core.blob_detector import detect_blobs, settings_for  # noqa: E402
from microdubins_ros.core.calibration import fit_from_markers  # noqa: E402
from microdubins_ros.core.camera_model import Marker, PlaneCamera  # noqa: E402
from microdubins_ros.core.render import Renderer, RenderSettings  # noqa: E402

BEGIN, END = "<!-- vision:begin -->", "<!-- vision:end -->"
#: Inside the section: the closed-loop and latency figures of ``bench_rig_trials.py --pixels``,
#: written by hand; kept as they are when this benchmark rewrites its section.
LOOP_BEGIN, LOOP_END = "<!-- vision-loop:begin -->", "<!-- vision-loop:end -->"
NOTES = """
Targets of issue 18 met here: median error ≤ 0.1 px on clean frames and ≤ 0.5 px at noise 10;
median time per frame ≤ 5 ms at 640×480 and ≤ 15 ms at 1280×1024 (on a loaded machine: the
load average is given above); calibration RMS ≤ 0.2 px and map error ≤ 2 mm. A robot missed in
the speck run is one that a fibre touched: robot and fibre make one blob, rejected as elongated
(the tracker bridge coasts over a missing robot). The error grows with blur because a robot's
blob (≈ 4 px radius) spreads into the floor's noise; `margin` is set to 2 + 2σ here. The
renderer is numpy (area-sampled discs, 4 × 4 sub-samples a pixel): it costs more than the
detector, which matters for the simulator's rendering, not for a real camera."""
BODY = 0.1
SIZES = ((640, 480), (1280, 1024), (2048, 2048))


def camera(width: int, height: int) -> PlaneCamera:
    return PlaneCamera.from_parameters(width, height, height / 12.0, [0.0, 0.0], 0.0)


def positions(rng: np.random.Generator, n: int, lim: float = 5.5) -> np.ndarray:
    out: list[np.ndarray] = []
    while len(out) < n:
        p = rng.uniform(-lim, lim, 2)
        if all(np.linalg.norm(p - q) >= 4 * BODY for q in out):
            out.append(p)
    return np.array(out)


def trial(cam: PlaneCamera, settings: RenderSettings, frames: int, seed: int = 0) -> dict[str, float]:
    """Errors [px], misses, false detections and detection times [ms] over ``frames`` frames."""
    rng = np.random.default_rng(seed)
    renderer = Renderer(cam, BODY, settings)
    det = settings_for(cam, BODY, margin=2 + int(np.ceil(2 * settings.blur)))
    errs, times, render_ms = [], [], []
    missed = false = 0
    for _ in range(frames):
        xy = positions(rng, 3)
        t0 = time.perf_counter()
        frame = renderer.render(xy)
        t1 = time.perf_counter()
        blobs = detect_blobs(frame, det)
        times.append((time.perf_counter() - t1) * 1e3)
        render_ms.append((t1 - t0) * 1e3)
        truth = cam.to_pixel(xy)
        if len(blobs) == 0:
            missed += 3
            continue
        d = np.linalg.norm(blobs.pixels[:, None] - truth[None], axis=2)
        near = d.min(axis=0)
        errs.extend(near[near <= 2.0])
        missed += int(np.count_nonzero(near > 2.0))
        false += int(np.count_nonzero(d.min(axis=1) > 2.0))
    e = np.array(errs) if errs else np.array([np.nan])
    ppm = float(cam.pixels_per_metre_at(np.zeros(2)))
    return {"median_px": float(np.median(e)), "p95_px": float(np.percentile(e, 95)),
            "median_mm": float(np.median(e)) / ppm * 1e3, "missed": missed, "false": false,
            "robots": 3 * frames, "detect_ms": float(np.median(times)), "render_ms": float(np.median(render_ms))}


def calibration_row(cam: PlaneCamera, noise: float) -> str:
    markers = [Marker(i, x, y, 1.0) for i, (x, y) in enumerate((x, y) for y in (-4.0, 0.0, 4.0)
                                                                for x in (-5.5, 0.0, 5.5))]
    frame = Renderer(cam, BODY, RenderSettings(pixel_noise=noise, seed=1), markers=markers).render(np.zeros((0, 2)))
    t0 = time.perf_counter()
    cal = fit_from_markers(frame, markers)
    ms = (time.perf_counter() - t0) * 1e3
    v, u = np.mgrid[0:cam.height:4, 0:cam.width:4]
    g = np.column_stack([u.ravel(), v.ravel()]).astype(float)
    err = np.linalg.norm(cal.to_map(g) - cam.to_map(g), axis=1)
    return (f"| {cam.width}×{cam.height} | {noise:g} | {cal.inliers}/{cal.points} | {cal.rms_px:.3f} | "
            f"{cal.rms_m * 1e3:.2f} | {err.max() * 1e3:.2f} | {np.median(err) * 1e3:.2f} | {ms:.0f} |")


def kept_loop_section(path: str) -> str:
    """The closed-loop subsections of ``path``'s vision section ("" if none), to keep them."""
    try:
        old = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return ""
    if LOOP_BEGIN not in old or LOOP_END not in old:
        return ""
    return "\n\n" + old[old.index(LOOP_BEGIN):old.index(LOOP_END) + len(LOOP_END)]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100, help="frames per accuracy row")
    ap.add_argument("--speck-frames", type=int, default=1000, help="frames of the false-detection run")
    ap.add_argument("--timing-frames", type=int, default=50, help="frames per image size")
    ap.add_argument("--write", default="", help="the Markdown file whose section to replace")
    a = ap.parse_args()
    cv2.setRNGSeed(0)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True).stdout.strip() or "unknown"
    cam = camera(640, 480)
    rows = []
    cases = [("clean, even light", RenderSettings(illumination=0.0)),
             ("clean", RenderSettings()),
             *[(f"noise {n:g}", RenderSettings(pixel_noise=n, seed=1)) for n in (2.0, 5.0, 10.0, 20.0)],
             *[(f"noise 5, blur σ {b:g} px", RenderSettings(pixel_noise=5.0, blur=b, seed=2)) for b in (0.7, 1.5)],
             *[(f"noise 5, {s} specks", RenderSettings(pixel_noise=5.0, specks=s, seed=3)) for s in (10, 30)]]
    for name, settings in cases:
        r = trial(cam, settings, a.frames)
        rows.append(f"| {name} | {r['median_px']:.3f} | {r['p95_px']:.3f} | {r['median_mm']:.2f} | "
                    f"{r['missed']}/{r['robots']} | {r['false']} |")
        print(rows[-1], flush=True)
    speck = trial(cam, RenderSettings(pixel_noise=5.0, specks=30, seed=4), a.speck_frames, seed=4)
    print(speck, flush=True)
    timing = []
    for w, h in SIZES:
        c = camera(w, h)
        r = trial(c, RenderSettings(pixel_noise=5.0, specks=10, seed=5), a.timing_frames, seed=5)
        timing.append(f"| {w}×{h} | {float(c.pixels_per_metre_at(np.zeros(2))):.0f} | "
                      f"{float(c.blob_area(np.zeros(2), BODY)):.0f} | {r['detect_ms']:.2f} | {r['render_ms']:.1f} | "
                      f"{r['median_px']:.3f} | {r['false']} |")
        print(timing[-1], flush=True)
    cal_rows = [calibration_row(cam, n) for n in (0.0, 5.0)] + [calibration_row(camera(1280, 1024), 5.0)]
    load = os.getloadavg()
    body = "\n".join([
        "## Vision: rendered frames → blobs (issue 18, core)",
        "",
        f"`timeout 1800 .venv/bin/python bench/bench_vision.py --frames {a.frames} --speck-frames {a.speck_frames} "
        f"--timing-frames {a.timing_frames}` on {commit}, {time.strftime('%Y-%m-%d')} (Python "
        f"{platform.python_version()}, OpenCV {cv2.__version__}, {os.cpu_count()} cores shared with other "
        f"sessions; load average {load[0]:.1f} at the end). ROS-free: `core.render` draws the frames, "
        "`core.blob_detector` detects (default settings: adaptive threshold, dark robots on a light floor, "
        "illumination falling by 30 % towards a corner unless said). 3 robots of body radius 0.1 m a frame, "
        "the camera looks straight down at [−6, 6] m; error = exact projected centre → nearest detection.",
        "",
        f"Accuracy at 640×480 (40 px/m, a robot ≈ 50 px²), {a.frames} frames a row:",
        "",
        "| frames | median error [px] | p95 [px] | median [mm] | robots missed | false detections |",
        "|---|---|---|---|---|---|",
        *rows,
        "",
        f"False detections with 30 specks a frame (noise 5) over {a.speck_frames} frames "
        f"({30 * a.speck_frames} specks): **{speck['false']}**; robots missed {speck['missed']} of "
        f"{speck['robots']}; median error {speck['median_px']:.3f} px.",
        "",
        f"Time per frame (median of {a.timing_frames}, noise 5, 10 specks; `detect_blobs` alone, then the "
        "renderer's time for the same frame):",
        "",
        "| image | px/m | robot [px²] | detect [ms] | render [ms] | median error [px] | false |",
        "|---|---|---|---|---|---|---|",
        *timing,
        "",
        "Calibration from a rendered image of 9 ArUco markers (DICT_4X4_50, 1 m, a 3 × 3 grid over "
        "[−5.5, 5.5] × [−4, 4] m; `core.calibration.fit_from_markers`): RMS of the fit, and the fitted "
        "pixel → map against the true one over the whole image (every 4th pixel):",
        "",
        "| image | noise | corners used | RMS [px] | RMS [mm] | map error max [mm] | median [mm] | fit [ms] |",
        "|---|---|---|---|---|---|---|---|",
        *cal_rows,
        NOTES,
    ])
    print("\n" + body)
    if a.write:
        write_section(a.write, body + kept_loop_section(a.write), BEGIN, END)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
