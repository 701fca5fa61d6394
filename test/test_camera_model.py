"""The camera model (core.camera_model): the shared parameters' conventions, map ↔ pixel both
ways at any tilt, the horizon, one-line refusals, and fiducial markers on the plane.  ROS-free."""
from __future__ import annotations

import math

import numpy as np
import pytest

from microdubins_ros.core.camera_model import (
    Marker,
    PlaneCamera,
    homography_from_view,
    markers_from_flat,
    markers_from_yaml,
)


def tilted(width: int = 640, height: int = 480) -> PlaneCamera:
    """A camera looking at the plane obliquely (the scale changes across the image by ~20 %)."""
    h = homography_from_view(width, height, 40.0, (0.5, -0.3), 0.4)
    h[2, 0], h[2, 1] = 0.012, -0.018
    return PlaneCamera(width, height, h)


def test_the_shared_parameters_conventions():
    cam = PlaneCamera.from_parameters(640, 480, 40.0, [1.0, 2.0], 0.0)
    # the view centre is seen at the image centre (pixel centres at integers)
    assert np.allclose(cam.to_pixel(np.array([1.0, 2.0])), [319.5, 239.5])
    # rotation 0: map +x is image right, map +y image up; the scale is camera_pixels_per_metre
    assert np.allclose(cam.to_pixel(np.array([2.0, 2.0])), [359.5, 239.5])
    assert np.allclose(cam.to_pixel(np.array([1.0, 3.0])), [319.5, 199.5])
    # camera_rotation θ is the direction of the image's u axis in the map
    rot = PlaneCamera.from_parameters(640, 480, 40.0, [0.0, 0.0], 0.5)
    assert np.allclose(rot.to_pixel(np.array([math.cos(0.5), math.sin(0.5)])), [359.5, 239.5])
    assert np.allclose(cam.pixels_per_metre_at(np.array([[0.0, 0.0], [5.0, -3.0]])), 40.0)
    assert cam.blob_area(np.array([0.0, 0.0]), 0.1) == pytest.approx(math.pi * 16.0)


def test_a_general_homography_replaces_them_and_maps_both_ways():
    cam = tilted()
    same = PlaneCamera.from_parameters(640, 480, 1.0, [9.0, 9.0], 3.0, list(cam.map_to_pixel.reshape(-1) * 7.0))
    xy = np.random.default_rng(0).uniform(-6.0, 6.0, (50, 2))
    assert np.allclose(same.to_pixel(xy), cam.to_pixel(xy), atol=1e-9)  # scale-free: same camera
    assert np.allclose(cam.to_map(cam.to_pixel(xy)), xy, atol=1e-9)
    uv = np.random.default_rng(1).uniform(0.0, 479.0, (50, 2))
    assert np.allclose(cam.to_pixel(cam.to_map(uv)), uv, atol=1e-7)
    # the local scale is that of a small step: √|det J|
    p, eps = np.array([1.0, 1.5]), 1e-6
    j = np.column_stack([(cam.to_pixel(p + [eps, 0]) - cam.to_pixel(p - [eps, 0])) / (2 * eps),
                         (cam.to_pixel(p + [0, eps]) - cam.to_pixel(p - [0, eps])) / (2 * eps)])
    assert cam.pixels_per_metre_at(p) == pytest.approx(math.sqrt(abs(np.linalg.det(j))), rel=1e-6)
    scales = cam.pixels_per_metre_at(cam.view_corners() * 0.9)
    assert scales.max() / scales.min() > 1.1  # it is tilted


def test_points_beyond_the_horizon_have_no_pixel():
    cam = tilted()
    far = np.array([[-1e4, 1e4]])  # w < 0 for this tilt
    assert np.isnan(cam.to_pixel(far)).all()
    assert not cam.in_view(far).any()
    assert cam.in_view(np.array([0.5, -0.3]), margin=100.0)


@pytest.mark.parametrize("args, message", [
    ((0, 480, 40.0), "image size"),
    ((640, 480, 0.0), "camera_pixels_per_metre must be > 0"),
    ((640, 480, float("nan")), "camera_pixels_per_metre must be > 0"),
    ((640, 480, 40.0, [1.0]), "camera_view_center must be [x, y]"),
    ((640, 480, 40.0, [0.0, 0.0], float("inf")), "camera_rotation must be finite"),
    ((640, 480, 40.0, [0.0, 0.0], 0.0, [1.0] * 8), "camera_homography must have 9 numbers"),
    ((640, 480, 40.0, [0.0, 0.0], 0.0, [1.0] * 9), "singular"),
    ((640, 480, 40.0, [0.0, 0.0], 0.0, [1, 0, 0, 0, 1, 0, 0, 0, float("nan")]), "finite"),
    ((100000, 100000, 40.0), "more than"),
])
def test_bad_parameters_are_refused_with_one_line(args, message):
    with pytest.raises(ValueError) as err:
        PlaneCamera.from_parameters(*args)
    assert message in str(err.value) and "\n" not in str(err.value)


def test_marker_corners_are_in_aruco_order_and_yaml_is_checked():
    m = Marker(3, 1.0, 2.0, 0.5)
    assert np.allclose(m.corners(), [[0.75, 2.25], [1.25, 2.25], [1.25, 1.75], [0.75, 1.75]])
    turned = Marker(3, 1.0, 2.0, 0.5, math.pi / 2).corners()
    assert np.allclose(turned[0], [0.75, 1.75])  # the top-left corner turned a quarter counter-clockwise
    ms = markers_from_yaml({"markers": [{"id": 0, "x": 0, "y": 0, "size": 1}, {"id": 1, "x": 2, "y": 0, "size": 1,
                                                                               "yaw": 0.1}]})
    assert [m.id for m in ms] == [0, 1] and ms[1].yaw == 0.1
    for doc, message in (([], "expected a list"), ([{"id": 0, "x": 0}], "entry 0 must have"),
                         ([{"id": 0, "x": 0, "y": 0, "size": -1}], "size must be > 0"),
                         ([{"id": 0, "x": 0, "y": 0, "size": 1}] * 2, "unique"),
                         ([{"id": "a", "x": 0, "y": 0, "size": 1}], "entry 0")):
        with pytest.raises(ValueError, match=message) as err:
            markers_from_yaml(doc)
        assert "\n" not in str(err.value)


def test_markers_from_a_flat_parameter():
    ms = markers_from_flat([0, 1.0, 2.0, 0.5, 0.0, 7, -1.0, 0.0, 0.4, 0.3])
    assert ms == [Marker(0, 1.0, 2.0, 0.5, 0.0), Marker(7, -1.0, 0.0, 0.4, 0.3)]
    assert markers_from_flat([]) == []
    for values, message in (([0, 1, 2, 3], "5 numbers a marker"), ([0.5, 0, 0, 1, 0], "must be an integer"),
                            ([1, 0, 0, 0, 0], "size must be > 0")):
        with pytest.raises(ValueError, match=message) as err:
            markers_from_flat(values)
        assert "\n" not in str(err.value)
