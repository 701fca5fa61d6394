"""Rendered frames (core.render) through the blob detector (core.blob_detector): sub-pixel
centroids against the exact projected centres, the exposure stamp at mid-exposure, specks
gated away, touching robots split or reported once, the threshold modes and polarities, and
image buffers checked (core.image_buffer) with one-line errors.  ROS-free, 640×480 frames."""
from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from microdubins_ros.core.blob_detector import Blobs, DetectorSettings, detect_blobs, settings_for
from microdubins_ros.core.camera_model import PlaneCamera, homography_from_view
from microdubins_ros.core.image_buffer import ImageError, decode_compressed, image_array, to_gray
from microdubins_ros.core.render import Renderer, RenderSettings, exposure_positions, smear_substeps

BODY = 0.1  # m: robot_body_radius's default, 0.1 R with R = 1 m
CAM = PlaneCamera.from_parameters(640, 480, 40.0, [0.0, 0.0], 0.0)  # sees [-8, 8] × [-6, 6] m


def spread_positions(rng: np.random.Generator, n: int, lim: float = 5.5, gap: float = 4 * BODY) -> np.ndarray:
    """``n`` random map points inside the view, at least ``gap`` apart (robots do not overlap)."""
    out: list[np.ndarray] = []
    while len(out) < n:
        p = rng.uniform(-lim, lim, 2)
        if all(np.linalg.norm(p - q) >= gap for q in out):
            out.append(p)
    return np.array(out)


def errors(blobs: Blobs, truth_px: np.ndarray, match_px: float = 2.0) -> tuple[np.ndarray, int, int]:
    """(each found robot's error [px], robots missed, false detections) of one frame."""
    if len(blobs) == 0:
        return np.zeros(0), truth_px.shape[0], 0
    d = np.linalg.norm(blobs.pixels[:, None, :] - truth_px[None, :, :], axis=2)
    nearest = d.min(axis=0)
    return nearest[nearest <= match_px], int(np.count_nonzero(nearest > match_px)), \
        int(np.count_nonzero(d.min(axis=1) > match_px))


def run(settings: RenderSettings, frames: int, robots: int = 3, camera: PlaneCamera = CAM,
        detector: DetectorSettings | None = None, seed: int = 0) -> tuple[np.ndarray, int, int]:
    rng = np.random.default_rng(seed)
    renderer = Renderer(camera, BODY, settings)
    det = detector or settings_for(camera, BODY)
    errs, missed, false = [], 0, 0
    for _ in range(frames):
        xy = spread_positions(rng, robots)
        e, m, f = errors(detect_blobs(renderer.render(xy), det), camera.to_pixel(xy))
        errs.append(e)
        missed += m
        false += f
    return np.concatenate(errs), missed, false


def test_clean_frames_median_error_at_most_a_tenth_of_a_pixel():
    for illumination in (0.0, 0.3):  # even light, and light falling by 30 % towards a corner
        err, missed, false = run(RenderSettings(illumination=illumination), frames=10)
        assert missed == 0 and false == 0
        assert np.median(err) <= 0.1, (illumination, np.median(err))


def test_noise_10_grey_levels_median_error_at_most_half_a_pixel():
    err, missed, false = run(RenderSettings(pixel_noise=10.0, seed=1), frames=20)
    assert missed == 0 and false == 0
    assert np.median(err) <= 0.5, np.median(err)


def test_blur_and_a_tilted_camera_keep_subpixel_centroids():
    err, missed, false = run(RenderSettings(pixel_noise=5.0, blur=1.0, seed=2), frames=10,
                             detector=settings_for(CAM, BODY, margin=3))
    assert missed == 0 and false == 0 and np.median(err) <= 0.1
    # blurred by σ = 1.5 px, a robot's blob is 1.6 robots' area: one robot still (no waist)
    err, missed, false = run(RenderSettings(pixel_noise=5.0, blur=1.5, seed=2), frames=10,
                             detector=settings_for(CAM, BODY, margin=5))
    assert missed == 0 and false == 0 and np.median(err) <= 0.2
    h = homography_from_view(640, 480, 40.0, [0.0, 0.0], 0.3)
    h[2, 0], h[2, 1] = 0.01, -0.015  # a disc is an ellipse, its area changes across the image
    tilt = PlaneCamera(640, 480, h)
    det = settings_for(tilt, BODY, min_area=0.3, max_area=2.0)
    rng = np.random.default_rng(3)
    renderer = Renderer(tilt, BODY, RenderSettings(pixel_noise=5.0, seed=3))
    errs = []
    for _ in range(10):
        xy = spread_positions(rng, 3, lim=4.0)
        xy = xy[tilt.in_view(xy, margin=10.0)]
        e, m, f = errors(detect_blobs(renderer.render(xy), det), tilt.to_pixel(xy))
        assert m == 0 and f == 0
        errs.append(e)
    assert np.median(np.concatenate(errs)) <= 0.1


def test_specks_give_no_false_detection_in_200_frames():
    """30 specks a 320×240 frame (dots below the area gate, fibres below the circularity gate):
    6,000 specks, no detection that is not a robot (the bench runs 1,000 640×480 frames)."""
    small = PlaneCamera.from_parameters(320, 240, 40.0, [0.0, 0.0], 0.0)
    rng = np.random.default_rng(4)
    renderer = Renderer(small, BODY, RenderSettings(pixel_noise=5.0, specks=30, seed=4))
    det = settings_for(small, BODY)
    errs, missed, false = [], 0, 0
    for _ in range(200):
        xy = spread_positions(rng, 2, lim=2.5)
        e, m, f = errors(detect_blobs(renderer.render(xy), det), small.to_pixel(xy))
        errs.append(e)
        missed += m
        false += f
    err = np.concatenate(errs)
    assert false == 0
    assert missed <= 2  # a fibre across a robot may (rarely) merge with it
    assert np.median(err) <= 0.1


def test_a_smeared_robot_is_found_at_mid_exposure():
    """The stamp is mid-exposure: a robot smeared over 4-8 px along its arc is detected at the
    centre of the exposure's arc, not where it was when the exposure began; a blob of 1.7
    robots' area without a waist is one smeared robot, not two touching ones."""
    states = np.array([[-2.0, 1.0, 0.3], [3.0, -2.0, 2.5], [0.0, 4.0, -1.0]])
    radius, rate, exposure = 1.0, np.array([5.0, -5.0, 10.0]), 0.02  # 1 m arcs at 5-10 m/s for 20 ms
    k = smear_substeps(CAM, states, radius, rate, exposure)
    assert k >= 16
    path = exposure_positions(states, radius, rate, exposure, k)
    assert np.allclose(path.mean(axis=0), states[:, :2], atol=2e-3)  # symmetric about the stamp
    renderer = Renderer(CAM, BODY, RenderSettings(pixel_noise=2.0))
    blobs = detect_blobs(renderer.render(path), settings_for(CAM, BODY))
    err, missed, false = errors(blobs, CAM.to_pixel(states[:, :2]))
    assert missed == 0 and false == 0 and np.all(blobs.robots == 1)
    assert np.max(err) <= 0.15, err  # the arc's centroid lies R θ²/24 = 0.07 px inside it
    start, _, _ = errors(blobs, CAM.to_pixel(path[0]), match_px=10.0)
    assert np.min(start) > 1.5  # where the exposure began is 2-4 px away
    assert blobs.areas.max() > 1.6 * settings_for(CAM, BODY).expected_area


def test_a_smeared_robot_reported_once_is_one_robot_and_a_robot_cut_by_the_edge_is_rejected():
    states = np.array([[0.0, 0.0, 0.3]])
    path = exposure_positions(states, 1.0, 10.0, 0.02, 32)  # 8 px of smear: 1.7 robots' area
    frame = Renderer(CAM, BODY, RenderSettings(pixel_noise=2.0)).render(path)
    once = detect_blobs(frame, settings_for(CAM, BODY, split_touching=False))
    assert len(once) == 1 and once.robots.tolist() == [1]
    edge = CAM.to_map(np.array([[1.0, 100.0]]))  # centre 1 px inside the left edge
    blobs = detect_blobs(Renderer(CAM, BODY, RenderSettings()).render(edge), settings_for(CAM, BODY))
    assert len(blobs) == 0 and blobs.rejected["border"] == 1


def test_touching_robots_are_split_or_reported_once():
    renderer = Renderer(CAM, BODY, RenderSettings(pixel_noise=2.0, seed=5))
    det = settings_for(CAM, BODY)
    for centre in ([1.0, 1.0], [-3.3, 2.7]):
        xy = np.array([centre, [centre[0] + 2 * BODY, centre[1] + 0.01]])  # touching
        frame = renderer.render(xy)
        blobs = detect_blobs(frame, det)
        err, missed, false = errors(blobs, CAM.to_pixel(xy))
        assert blobs.split == 1 and missed == 0 and false == 0 and np.max(err) <= 0.3
        once = detect_blobs(frame, replace(det, split_touching=False))
        assert len(once) == 1 and once.robots.tolist() == [2]
        assert np.allclose(once.pixels[0], CAM.to_pixel(xy).mean(axis=0), atol=0.2)


@pytest.mark.parametrize("threshold, polarity", [("fixed", "dark"), ("otsu", "dark"), ("adaptive", "light"),
                                                 ("otsu", "light")])
def test_threshold_modes_and_polarities(threshold, polarity):
    floor, robot = (200.0, 40.0) if polarity == "dark" else (30.0, 220.0)
    # a global threshold (fixed, Otsu) needs even light; the adaptive one does not
    settings = RenderSettings(floor=floor, robot=robot, illumination=0.3 if threshold == "adaptive" else 0.0,
                              pixel_noise=3.0, seed=6)
    det = settings_for(CAM, BODY, threshold=threshold, polarity=polarity, threshold_value=120.0)
    err, missed, false = run(settings, frames=5, detector=det, seed=6)
    assert missed == 0 and false == 0 and np.median(err) <= 0.1


def test_mono16_and_colour_frames_give_the_same_centroids():
    rng = np.random.default_rng(7)
    xy = spread_positions(rng, 3)
    mono = Renderer(CAM, BODY, RenderSettings()).render(xy)
    det = settings_for(CAM, BODY)
    ref = detect_blobs(mono, det).pixels
    wide = mono.astype(np.uint16) * 257
    raw16 = image_array("mono16", 640, 480, 1280, wide.astype(">u2").tobytes(), is_bigendian=True)
    assert np.array_equal(raw16, wide)
    assert np.allclose(detect_blobs(raw16, det).pixels, ref, atol=1e-3)
    for enc, channels in (("bgr8", 3), ("rgb8", 3), ("bgra8", 4), ("rgba8", 4), ("8UC3", 3)):
        colour = np.dstack([mono] * channels)
        arr = image_array(enc, 640, 480, 640 * channels, colour.tobytes())
        assert np.allclose(detect_blobs(to_gray(arr, enc), det).pixels, ref, atol=1e-3)
    padded = np.zeros((480, 644), np.uint8)
    padded[:, :640] = mono  # a step with row padding: a strided view, which OpenCV reads as it is
    view = image_array("mono8", 640, 480, 644, padded.tobytes())
    assert np.array_equal(view, mono) and np.allclose(detect_blobs(view, det).pixels, ref)
    ok, png = cv2.imencode(".png", mono)
    assert ok and np.array_equal(decode_compressed("mono8; png compressed", png.tobytes()), mono)


@pytest.mark.parametrize("fields, message", [
    (("yuv422", 4, 4, 8, bytes(32)), "unsupported image encoding 'yuv422'"),
    (("mono8", 0, 4, 0, b""), "zero size"),
    (("mono8", 20000, 20000, 20000, bytes(100)), "larger than"),
    (("bgr8", 4, 4, 4, bytes(16)), "step 4 is less than width × bytes per pixel = 12"),
    (("mono8", 4, 4, 4, bytes(15)), "15 bytes, but step × height = 4 × 4 = 16"),
    (("mono16", 4, 4, 8, bytes(64)), "64 bytes"),
    (("mono8", 4, 4, 4, 12345), "not a byte buffer"),
])
def test_bad_buffers_give_one_line(fields, message):
    with pytest.raises(ImageError) as err:
        image_array(*fields)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_corrupt_compressed_frames_give_one_line():
    frame = Renderer(CAM, BODY, RenderSettings()).render(np.zeros((1, 2)))
    ok, jpeg = cv2.imencode(".jpg", frame)
    for fmt, data, message in (("jpeg", jpeg.tobytes()[:300], "does not decode"), ("jpeg", b"", "empty"),
                               ("tiff", jpeg.tobytes(), "unsupported compressed image format")):
        with pytest.raises(ImageError, match=message) as err:
            decode_compressed(fmt, data)
        assert "\n" not in str(err.value)


def test_detector_settings_and_input_are_checked():
    for kwargs, message in (({"threshold": "magic"}, "threshold must be one of"),
                            ({"polarity": "grey"}, "polarity must be one of"),
                            ({"adaptive_block": 4}, "adaptive_block must be odd"),
                            ({"min_circularity": 2.0}, "min_circularity")):
        with pytest.raises(ValueError, match=message):
            DetectorSettings(**kwargs)
    with pytest.raises(ValueError, match="2-D uint8 or uint16"):
        detect_blobs(np.zeros((4, 4, 3), np.uint8), DetectorSettings())
    assert len(detect_blobs(np.full((48, 64), 200, np.uint8), DetectorSettings(expected_area=50.0))) == 0
