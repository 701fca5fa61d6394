"""Calibration (core.calibration): the pixel → map homography from point pairs and from ArUco
markers in a rendered frame, its RMS errors, the refusals (fewer than 4 pairs, collinear,
degenerate, singular), and the calibration file.  ROS-free."""
from __future__ import annotations

import numpy as np
import pytest

from microdubins_ros.core.calibration import (
    Calibration,
    detect_markers,
    fit_from_markers,
    fit_homography,
    pairs_from_yaml,
    read_calibration,
    write_calibration,
)
from microdubins_ros.core.camera_model import Marker, PlaneCamera, homography_from_view
from microdubins_ros.core.render import Renderer, RenderSettings

# the camera of the simulated rig: 640×480, 40 px/m, seeing [-8, 8] × [-6, 6] m, a little turned
CAM = PlaneCamera.from_parameters(640, 480, 40.0, [0.0, 0.0], 0.1)
MARKERS = [Marker(i, x, y, 1.0) for i, (x, y) in enumerate((x, y) for y in (-4.0, 0.0, 4.0) for x in (-5.5, 0.0, 5.5))]


def tilted() -> PlaneCamera:
    h = homography_from_view(640, 480, 40.0, [0.0, 0.0], 0.1)
    h[2, 0], h[2, 1] = 0.01, -0.015
    return PlaneCamera(640, 480, h)


def grid(step: int = 16) -> np.ndarray:
    v, u = np.mgrid[0:480:step, 0:640:step]
    return np.column_stack([u.ravel(), v.ravel()]).astype(float)


def test_exact_pairs_give_the_homography_and_ransac_drops_an_outlier():
    cam = tilted()
    xy = np.random.default_rng(0).uniform(-5.0, 5.0, (12, 2))
    uv = cam.to_pixel(xy)
    cal = fit_homography(uv, xy, image_size=(640, 480))
    assert cal.rms_px < 1e-4 and cal.rms_m < 1e-5 and cal.inliers == cal.points == 12  # OpenCV's LM tolerance
    assert np.allclose(cal.to_map(grid()), cam.to_map(grid()), atol=1e-5)
    assert np.allclose(cal.camera().to_pixel(xy), uv, atol=1e-4)
    bad = uv.copy()
    bad[3] += [25.0, -40.0]  # a mismatched pair
    robust = fit_homography(bad, xy)
    assert robust.inliers == 11 and robust.points == 12 and robust.rms_px < 1e-4


def test_a_rendered_marker_image_calibrates_to_a_fifth_of_a_pixel_and_2_mm():
    frame = Renderer(CAM, 0.1, RenderSettings(pixel_noise=5.0, seed=1), markers=MARKERS).render(np.zeros((0, 2)))
    cal = fit_from_markers(frame, MARKERS)
    assert cal.inliers == cal.points == 36 and cal.source == "markers [0, 1, 2, 3, 4, 5, 6, 7, 8]"
    assert cal.rms_px <= 0.2, cal.rms_px
    err = np.linalg.norm(cal.to_map(grid()) - CAM.to_map(grid()), axis=1)  # over the whole view
    assert err.max() <= 0.002, err.max()
    # a tilted camera too, inside the markers' span
    cam = tilted()
    frame = Renderer(cam, 0.1, RenderSettings(pixel_noise=5.0, seed=2), markers=MARKERS).render(np.zeros((0, 2)))
    cal = fit_from_markers(frame, MARKERS)
    inside = grid()[np.all(np.abs(cam.to_map(grid())) <= [5.5, 4.0], axis=1)]
    assert cal.rms_px <= 0.2 and np.linalg.norm(cal.to_map(inside) - cam.to_map(inside), axis=1).max() <= 0.002


def test_corners_are_unbiased_where_the_edges_follow_pixel_rows():
    """Edges along pixel rows and columns at fractional offsets (an odd scale, a camera square
    to the markers) are where interpolated half-level crossings are biased by up to 0.1 px."""
    cam = PlaneCamera.from_parameters(640, 480, 37.3, [0.013, 0.021], 0.0)
    frame = Renderer(cam, 0.1, RenderSettings(), markers=MARKERS).render(np.zeros((0, 2)))
    cal = fit_from_markers(frame, MARKERS)
    assert cal.rms_px <= 0.02, cal.rms_px
    assert np.linalg.norm(cal.to_map(grid()) - cam.to_map(grid()), axis=1).max() <= 0.0005


def test_markers_not_seen_are_named_and_unknown_ones_ignored():
    shown = MARKERS[:4]
    frame = Renderer(CAM, 0.1, RenderSettings(), markers=shown).render(np.zeros((0, 2)))
    assert sorted(detect_markers(frame)) == [0, 1, 2, 3]
    cal = fit_from_markers(frame, MARKERS[2:])  # 0 and 1 are not known, 4-8 are not in the image
    assert cal.points == 8 and cal.source == "markers [2, 3], not seen [4, 5, 6, 7, 8]"
    with pytest.raises(ValueError, match="none of the 2 known markers is seen") as err:
        fit_from_markers(frame, [Marker(20, 0, 0, 1), Marker(21, 1, 1, 1)])
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("uv, xy, message", [
    ([[0, 0], [1, 0], [0, 1]], [[0, 0], [1, 0], [0, 1]], "at least 4 point pairs, got 3"),
    ([[0, 0], [1, 1], [2, 2], [3, 3], [4, 4.0000001]], [[0, 0], [1, 0], [0, 1], [1, 1], [2, 3]],
     "pixel points are collinear"),
    ([[0, 0], [10, 0], [0, 10], [10, 10]], [[0, 0], [1, 0], [2, 0], [3, 0]], "map points are collinear"),
    ([[0, 0], [10, 0], [20, 0], [5, 10]], [[0, 0], [1, 0], [0, 1], [1, 1]], "degenerate"),
    ([[0, 0], [1, 0]], [[0, 0], [1, 0], [2, 0]], "2 pixel points but 3 map points"),
    ([[0, 0], [1, 0], [0, 1], [float("nan"), 1]], [[0, 0], [1, 0], [0, 1], [1, 1]], "finite"),
])
def test_too_few_collinear_or_degenerate_pairs_are_refused(uv, xy, message):
    with pytest.raises(ValueError, match=message) as err:
        fit_homography(np.array(uv, dtype=float), np.array(xy, dtype=float))
    assert "\n" not in str(err.value)


def test_the_calibration_file_round_trips(tmp_path):
    xy = np.random.default_rng(3).uniform(-5.0, 5.0, (8, 2))
    cal = fit_homography(tilted().to_pixel(xy), xy, image_size=(640, 480), source="points pairs.yaml")
    path = tmp_path / "calibration.yaml"
    write_calibration(path, cal)
    back = read_calibration(path)
    assert isinstance(back, Calibration) and back.image_size == (640, 480) and back.source == "points pairs.yaml"
    assert np.allclose(back.pixel_to_map, cal.pixel_to_map) and back.inliers == 8
    assert np.allclose(back.camera().to_map(grid()), tilted().to_map(grid()), atol=1e-5)


@pytest.mark.parametrize("text, message", [
    (None, "cannot read calibration file"),
    ("pixel_to_map: [1, 2", "invalid YAML"),
    ("rms_px: 0.1\n", "no pixel_to_map"),
    ("pixel_to_map: [1, 0, 0, 0, 1, 0, 0, 0]\n", "must be 9 numbers"),
    ("pixel_to_map: [1, 0, 0, 0, 1, 0, 0, 0, .nan]\n", "finite"),
    ("pixel_to_map: [1, 2, 3, 2, 4, 6, 0, 0, 1]\n", "singular"),
    ("pixel_to_map: [1, 0, 0, 0, 1, 0, 0, 0, 1]\nimage_width: wide\nimage_height: 2\n", "must be integers"),
])
def test_a_bad_calibration_file_gives_one_line(tmp_path, text, message):
    path = tmp_path / "calibration.yaml"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ValueError, match=message) as err:
        read_calibration(path)
    assert "\n" not in str(err.value)


def test_point_pairs_from_yaml():
    uv, xy = pairs_from_yaml({"points": [{"pixel": [1, 2], "map": [0.1, 0.2]}, {"pixel": [3, 4], "map": [0.3, 0.4]}]})
    assert uv.tolist() == [[1, 2], [3, 4]] and xy.tolist() == [[0.1, 0.2], [0.3, 0.4]]
    for doc, message in (({}, "expected a list"), ([{"pixel": [1, 2]}], "entry 0 must have pixel and map"),
                         ([{"pixel": ["a", 2], "map": [0, 0]}], "entry 0 pixel")):
        with pytest.raises(ValueError, match=message):
            pairs_from_yaml(doc)
