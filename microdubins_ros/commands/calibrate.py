"""Calibrate the camera: fit the pixel → map homography of one frame, write calibration.yaml.

The frame is an image file (PNG, JPEG, ...: anything OpenCV reads; colour is read as grey) or
the --index'th (default the first) sensor_msgs/Image or CompressedImage message on --topic of a
bag.  The pairs are --points PAIRS.yaml (a list of {pixel: [u, v], map: [x, y]}, pixel centres
at integers) or --markers MARKERS.yaml (a list of {id, x, y, size[, yaw]}: ArUco markers at known
map positions, their 4 corners each found in the frame).  RANSAC (--ransac-px) drops mismatched
pairs.  Prints the inliers and the reprojection RMS in px and m; writes the file the
camera_detector node reads (its calibration_file); --plot draws the frame with the measured and
the reprojected points.  Fewer than 4 points, collinear points, a singular fit, no known marker
seen, an unreadable frame: one line, exit 2.  Needs the vision extra (OpenCV):
pip install microdubins_ros[vision].
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from ..core.yaml_file import read_yaml
from .tool_args import UsageError, count, positive_float

MISSING_EXTRA = "calibration needs OpenCV: install the vision extra: pip install microdubins_ros[vision]"
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", metavar="IMAGE|BAG", help="an image file, or a bag (folder or .mcap) with --topic")
    parser.add_argument("--topic", help="the bag's image topic (sensor_msgs/Image or CompressedImage)")
    parser.add_argument("--index", type=count, default=0, metavar="N",
                        help="use the bag's N-th message on --topic (default 0: the first)")
    pairs = parser.add_mutually_exclusive_group(required=True)
    pairs.add_argument("--points", metavar="PAIRS.yaml", help="image ↔ map point pairs: [{pixel: [u, v], map: [x, y]}]")
    pairs.add_argument("--markers", metavar="MARKERS.yaml",
                       help="ArUco markers of known map positions: [{id, x, y, size[, yaw]}] (m, rad)")
    parser.add_argument("--dictionary", default=None, help="ArUco dictionary of --markers (default DICT_4X4_50)")
    parser.add_argument("--ransac-px", type=positive_float, default=2.0, metavar="PX",
                        help="RANSAC threshold: a pair farther than PX from the fit is an outlier (default 2)")
    parser.add_argument("-o", "--output", required=True, metavar="calibration.yaml", help="calibration file to write")
    parser.add_argument("--plot", metavar="FILE.png", help="draw the frame, the measured and the reprojected points")


def _gray8(img: np.ndarray) -> np.ndarray:
    """One uint8 grey channel (a 16-bit frame scaled by its maximum; ArUco reads 8 bits)."""
    import cv2
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY)
    if img.dtype != np.uint8:
        top = float(img.max()) or 1.0
        img = np.clip(np.rint(img.astype(np.float64) * (255.0 / top)), 0, 255).astype(np.uint8)
    return img


def read_image(path: str) -> np.ndarray:
    """An image file as one uint8 grey channel; ValueError (one line) if it does not read."""
    import cv2
    if not Path(path).is_file():
        raise UsageError(f"no image file '{path}'")
    img = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise UsageError(f"cannot read '{path}' as an image")
    return _gray8(img)


def read_bag_frame(path: str, topic: str, index: int) -> np.ndarray:
    """The ``index``'th image message on ``topic`` of a bag as one uint8 grey channel."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    from ..bag.reader import BagReader
    from ..core.image_buffer import decode_compressed, image_array, to_gray

    with BagReader(path) as bag:
        info = bag.topics.get(topic)
        if info is None:
            seen = sorted(t.name for t in bag.topics.values() if t.type in IMAGE_TYPES)
            raise UsageError(f"bag '{path}' has no topic {topic} (image topics: {', '.join(seen) or 'none'})")
        if info.type not in IMAGE_TYPES:
            raise UsageError(f"{topic} is {info.type}, not sensor_msgs/msg/Image or CompressedImage")
        schema = Schema(id=1, name=info.type, encoding=info.schema_encoding, data=info.schema_text.encode())
        try:
            decode = DecoderFactory().decoder_for(info.serialization_format, schema)
        except Exception as exc:  # mcap_ros2 raises its own types for a bad schema
            raise UsageError(f"cannot decode {topic} of '{path}': {exc}".splitlines()[0]) from None
        if decode is None:
            raise UsageError(f"cannot decode {topic} of '{path}' ({info.serialization_format})")
        for k, raw in enumerate(bag.messages([topic])):
            if k < index:
                continue
            try:
                msg: Any = decode(raw.data)
            except Exception as exc:  # a truncated or corrupt message
                raise UsageError(f"message {k} on {topic} does not decode: {type(exc).__name__}") from None
            if info.type.endswith("CompressedImage"):
                return _gray8(decode_compressed(msg.format, msg.data))
            arr = image_array(msg.encoding, msg.width, msg.height, msg.step, msg.data, bool(msg.is_bigendian))
            return _gray8(to_gray(arr, msg.encoding))
        raise UsageError(f"{topic} of '{path}' has {info.message_count} messages: none at index {index}")


def read_frame(args: argparse.Namespace) -> np.ndarray:
    """The frame of an image file, or of a bag (a folder or .mcap) with --topic."""
    src = Path(args.source)
    is_bag = src.is_dir() or src.suffix in (".mcap", ".db3")
    if is_bag and not args.topic:
        raise UsageError(f"'{src}' is a bag: give its image topic with --topic")
    if not is_bag and (args.topic or args.index):
        raise UsageError(f"--topic and --index are for a bag, and '{src}' is not one (a folder, .mcap or .db3)")
    return read_bag_frame(str(src), args.topic, args.index) if is_bag else read_image(str(src))


def plot_calibration(path: Path, gray: np.ndarray, cal: Any, pixels: np.ndarray, map_points: np.ndarray,
                     title: str) -> None:
    """The frame with the measured pixels (+) and the map points reprojected through the fit (x)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    h, w = gray.shape[:2]
    fig, ax = plt.subplots(figsize=(8.0, 8.0 * h / max(1, w) + 0.6))
    ax.imshow(gray, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    ax.plot(pixels[:, 0], pixels[:, 1], "+", color="tab:green", ms=10, mew=1.5, label="measured")
    re = cal.to_pixel(map_points)
    ax.plot(re[:, 0], re[:, 1], "x", color="tab:red", ms=7, mew=1.2, label="reprojected")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.legend(loc="best", fontsize=9)
    ax.set_title(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    try:
        import cv2  # noqa: F401
    except ImportError:
        raise UsageError(MISSING_EXTRA) from None
    from ..core import calibration as calib
    from ..core.camera_model import markers_from_yaml
    from ..core.render import ARUCO_DICTIONARY
    from ..plotting import check_output_file

    out = check_output_file(args.output)
    plot = check_output_file(args.plot) if args.plot else None
    if args.points:
        doc = read_yaml(args.points, "points file")
        pixels, map_points = calib.pairs_from_yaml(doc, f"points file '{args.points}'")
        markers = []
    else:
        markers = markers_from_yaml(read_yaml(args.markers, "markers file"), f"markers file '{args.markers}'")
    dictionary = args.dictionary or ARUCO_DICTIONARY
    if not hasattr(cv2.aruco, dictionary) or not dictionary.startswith("DICT_"):
        raise UsageError(f"unknown ArUco dictionary '{dictionary}' (e.g. DICT_4X4_50)")
    gray = read_frame(args)
    size = (int(gray.shape[1]), int(gray.shape[0]))
    if markers:
        cal = calib.fit_from_markers(gray, markers, dictionary, args.ransac_px)
        if plot is not None:  # the pairs again, for the picture
            seen, known = calib.detect_markers(gray, dictionary), {m.id: m for m in markers}
            used = sorted(set(seen) & set(known))
            pixels = np.concatenate([seen[i] for i in used])
            map_points = np.concatenate([known[i].corners() for i in used])
    else:
        cal = calib.fit_homography(pixels, map_points, args.ransac_px, size, f"points {args.points}")
    calib.write_calibration(out, cal)
    print(f"fit from {cal.source}: {cal.inliers} of {cal.points} points inliers (RANSAC {args.ransac_px:g} px)")
    print(f"reprojection RMS {cal.rms_px:.4g} px, {cal.rms_m:.4g} m")
    print(f"wrote {out}")
    if plot is not None:
        plot_calibration(plot, gray, cal, pixels, map_points,
                         f"{cal.inliers}/{cal.points} inliers, RMS {cal.rms_px:.3g} px, {cal.rms_m:.3g} m")
        print(f"wrote {plot}")
    return 0
