"""``microdubins calibrate``: the pixel → map homography of a rendered marker image (within
0.2 px and 2 mm of the true camera), of exact point pairs, and of a frame in a bag (Image and
CompressedImage); every refusal one line, exit 2.  ROS-free (in-process ``cli.main``; the bag's
messages are serialized by rclpy without a context)."""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from rclpy.serialization import serialize_message
from sensor_msgs.msg import CompressedImage, Image

from microdubins_ros import cli
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.core.calibration import read_calibration
from microdubins_ros.core.camera_model import Marker, PlaneCamera, homography_from_view
from microdubins_ros.core.render import Renderer, RenderSettings

CAM = PlaneCamera.from_parameters(640, 480, 40.0, [0.0, 0.0], 0.1)
MARKERS = [Marker(i, x, y, 1.0) for i, (x, y) in enumerate((x, y) for y in (-4.0, 0.0, 4.0) for x in (-5.5, 0.0, 5.5))]


def grid(step: int = 16) -> np.ndarray:
    v, u = np.mgrid[0:480:step, 0:640:step]
    return np.column_stack([u.ravel(), v.ravel()]).astype(float)


def tilted() -> PlaneCamera:
    h = homography_from_view(640, 480, 40.0, [0.0, 0.0], 0.1)
    h[2, 0], h[2, 1] = 0.01, -0.015
    return PlaneCamera(640, 480, h)


def calibrate(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    """(exit status, stdout, stderr) of ``microdubins calibrate ARGS`` run in this process."""
    try:
        code = cli.main(["calibrate", *map(str, args)])
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return code, out.out, out.err


def refused(capsys: pytest.CaptureFixture[str], *args: str | Path) -> str:
    code, _, err = calibrate(capsys, *args)
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, (code, err)
    return err


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A rendered marker frame (noise 5) as PNG, the markers' YAML, a frame without markers, a bag."""
    d = tmp_path_factory.mktemp("calibrate")
    frame = Renderer(CAM, 0.1, RenderSettings(pixel_noise=5.0, seed=1), markers=MARKERS).render(np.zeros((0, 2)))
    cv2.imwrite(str(d / "markers.png"), frame)
    cv2.imwrite(str(d / "blank.png"), Renderer(CAM, 0.1).render(np.zeros((0, 2))))
    (d / "markers.yaml").write_text(yaml.safe_dump(
        {"markers": [{"id": m.id, "x": m.x, "y": m.y, "size": m.size} for m in MARKERS]}))
    (d / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n not really")
    with BagWriter(d / "bag") as w:
        raw, comp = w.add_topic("/camera/image_raw", "sensor_msgs/msg/Image"), \
            w.add_topic("/camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage")
        other = w.add_topic("/camera/info", "sensor_msgs/msg/CompressedImage")
        t = 1_700_000_000_000_000_000
        blank = np.zeros_like(frame)
        for k, img in enumerate((blank, frame)):  # index 1 is the marker frame
            msg = Image(height=480, width=640, encoding="mono8", step=640, data=img.tobytes())
            w.write(raw, serialize_message(msg), t + k, t + k)
        ok, png = cv2.imencode(".png", frame)
        w.write(comp, serialize_message(CompressedImage(format="png", data=png.tobytes())), t + 5, t + 5)
        w.write(other, serialize_message(CompressedImage(format="jpeg", data=b"\xff\xd8 corrupt")), t + 6, t + 6)
    return {p.name: p for p in d.iterdir()}


def pairs_file(tmp_path: Path, pixels: list[list[float]], points: list[list[float]]) -> Path:
    path = tmp_path / "pairs.yaml"
    path.write_text(yaml.safe_dump([{"pixel": p, "map": m} for p, m in zip(pixels, points, strict=True)]))
    return path


def check_markers_fit(path: Path) -> None:
    cal = read_calibration(path)
    assert cal.inliers == cal.points == 36 and cal.rms_px <= 0.2 and cal.image_size == (640, 480)
    assert np.linalg.norm(cal.to_map(grid()) - CAM.to_map(grid()), axis=1).max() <= 0.002


def test_a_rendered_marker_image_calibrates_within_a_fifth_of_a_pixel_and_2_mm(capsys, files, tmp_path):
    code, out, err = calibrate(capsys, files["markers.png"], "--markers", files["markers.yaml"],
                               "-o", tmp_path / "c.yaml", "--plot", tmp_path / "c.png")
    assert code == 0, err
    assert "36 of 36 points inliers" in out and " px, " in out and " m" in out, out
    check_markers_fit(tmp_path / "c.yaml")
    assert (tmp_path / "c.png").stat().st_size > 10_000


def test_exact_point_pairs_give_the_exact_homography(capsys, files, tmp_path):
    cam = tilted()
    xy = np.random.default_rng(0).uniform(-5.0, 5.0, (8, 2))
    pairs = pairs_file(tmp_path, cam.to_pixel(xy).tolist(), xy.tolist())
    code, out, err = calibrate(capsys, files["blank.png"], "--points", pairs, "-o", tmp_path / "c.yaml",
                               "--plot", tmp_path / "p.png")
    assert code == 0 and "8 of 8 points inliers" in out, err
    cal = read_calibration(tmp_path / "c.yaml")
    assert cal.rms_px < 1e-4 and cal.rms_m < 1e-5
    assert np.allclose(cal.to_map(grid()), cam.to_map(grid()), atol=1e-5)
    assert (tmp_path / "p.png").is_file()


@pytest.mark.parametrize("topic, index", [("/camera/image_raw", "1"), ("/camera/image_raw/compressed", "0")])
def test_a_frame_from_a_bag(capsys, files, tmp_path, topic, index):
    code, out, err = calibrate(capsys, files["bag"], "--topic", topic, "--index", index,
                               "--markers", files["markers.yaml"], "-o", tmp_path / "c.yaml")
    assert code == 0, err
    check_markers_fit(tmp_path / "c.yaml")


SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


@pytest.mark.parametrize("pixels, points, says", [
    ([[10, 10], [50, 10], [50, 50]], SQUARE[:3], "at least 4 point pairs"),
    ([[10, 10], [20, 20], [30, 30], [40, 40], [50, 50]], SQUARE + [[2.0, 3.0]], "collinear"),
    ([[10, 10], [50, 10], [90, 10], [50, 50]], SQUARE, "singular"),
])
def test_bad_point_sets_are_refused(capsys, files, tmp_path, pixels, points, says):
    pairs = pairs_file(tmp_path, pixels, points)
    err = refused(capsys, files["blank.png"], "--points", pairs, "-o", tmp_path / "c.yaml")
    assert says in err and not (tmp_path / "c.yaml").exists()


def test_refusals_are_one_line(capsys, files, tmp_path, monkeypatch):
    m = ("--markers", files["markers.yaml"], "-o", tmp_path / "c.yaml")
    assert "none of the 9 known markers" in refused(capsys, files["blank.png"], *m)
    assert "cannot read" in refused(capsys, files["broken.png"], *m)
    assert "no image file" in refused(capsys, tmp_path / "nothing.png", *m)
    assert "give its image topic" in refused(capsys, files["bag"], *m)
    assert "image topics: /camera/image_raw" in refused(capsys, files["bag"], "--topic", "/nope", *m)
    assert "none at index 5" in refused(capsys, files["bag"], "--topic", "/camera/image_raw", "--index", "5", *m)
    assert "does not decode" in refused(capsys, files["bag"], "--topic", "/camera/info", *m)
    assert "does not exist" in refused(capsys, files["markers.png"], "--markers", files["markers.yaml"],
                                       "-o", tmp_path / "no" / "c.yaml")
    assert "markers file" in refused(capsys, files["markers.png"], "--markers", files["broken.png"],
                                     "-o", tmp_path / "c.yaml")
    assert not (tmp_path / "c.yaml").exists()
    monkeypatch.setitem(sys.modules, "cv2", None)  # OpenCV not installed
    assert "microdubins_ros[vision]" in refused(capsys, files["markers.png"], *m)
