"""A bag recorded with images replays through the detector (issue 18, item 4): a lab develops
its vision on recorded data.

``config/camera_sim.yaml`` runs a goal from pixels while the recorder records the rendered
frames (``sensor_msgs/Image``, 300 kB each at 30 Hz), the ground truth and the detections.
Then a stack of the camera detector and the tracker bridge alone (no simulator) runs and
``microdubins replay BAG`` plays the bag into it: /camera/image_raw is replayed (no live node
produces it), the bag's /camera/detections are not (the live detector produces them), and the
live detector's detections carry the replayed images' stamps, at the recorded ground truth.
"""
from __future__ import annotations

import copy
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from helpers import ROOT, PrivateNode, Stack, ready_stack, stop, wait_for_line

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CONFIG = ROOT / "config" / "camera_sim.yaml"
IMAGES, TRUTH, DETECTIONS = "/camera/image_raw", "/robots/ground_truth", "/camera/detections"
RECORD_S = 3.0           # sim seconds of a moving robot in the bag
TOLERANCE_M = 0.02       # detection vs ground truth (0.7 px at 35 px/m; the detector's error is ~0.1 px)


def _stack_nodes(cfg: dict[str, Any], enabled: set[str]) -> dict[str, Any]:
    cfg = copy.deepcopy(cfg)
    for name, node in cfg["launch"]["nodes"].items():
        node["enabled"] = name in enabled
    return cfg


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The camera_sim stack driving a goal, recorded for RECORD_S s of sim time while the robot moves."""
    tmp = tmp_path_factory.mktemp("camera_bag")
    bag = tmp / "bag"
    cfg = yaml.safe_load(CONFIG.read_text())
    cfg["launch"]["nodes"]["visualizer"]["enabled"] = False
    cfg["launch"]["nodes"]["recorder"] = {"module": "microdubins_ros.nodes.recorder", "enabled": True}
    cfg["recorder"] = {"ros__parameters": {"output": str(bag), "topics": [IMAGES, TRUTH, DETECTIONS],
                                           "topic_polling_interval": 0.05, "status_period": 0.2}}
    with ready_stack(cfg, tmp, "camera_record_client") as (stack, client):
        watcher = PrivateNode("camera_record_watch")
        try:
            written = watcher.recorder_written()
            assert watcher.spin_until(lambda: all(written().get(t, 0) > 0 for t in (IMAGES, TRUTH, DETECTIONS)),
                                      30.0), stack.log()[-3000:]
            gid = client.send_goal(3.0, 3.0, robot="robot1")
            assert client.verdict(gid, 60.0, ("executing",)), stack.log()[-3000:]  # moving from here on
            start = client.poses.stamp_ns
            assert client.wait_for(lambda: client.poses.stamp_ns > start + int(RECORD_S * 1e9), 30.0), \
                stack.log()[-3000:]
        finally:
            watcher.close()
        assert stack.interrupt(15) == 0, stack.log()[-3000:]
    assert (bag / "metadata.yaml").is_file()
    return bag


def _read(bag: Path) -> dict[str, list[tuple[int, Any]]]:
    """(header stamp ns, message) per topic of the bag."""
    from rclpy.serialization import deserialize_message

    from microdubins_ros.bag.reader import BagReader
    from microdubins_ros.nodes.messages import message_class, stamp_ns
    out: dict[str, list[tuple[int, Any]]] = {}
    with BagReader(bag) as reader:
        classes = {t: message_class(s.type) for t, s in reader.topics.items()}
        for m in reader.messages():
            msg = deserialize_message(m.data, classes[m.topic])
            out.setdefault(m.topic, []).append((stamp_ns(msg.header.stamp), msg))
    return out


def test_the_recorder_records_every_rendered_frame_whole(recorded: Path) -> None:
    """The frames the live detector saw while the recorder recorded are in the bag, whole (the
    simulator itself may skip frames on a loaded machine: it says so)."""
    bag = _read(recorded)
    frames = bag[IMAGES]
    stamps = [s for s, _ in frames]
    assert len(frames) >= 0.5 * 30 * RECORD_S, len(frames)
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    seen = {s for s, _ in bag[DETECTIONS] if stamps[0] <= s <= stamps[-1]}
    missing = seen - set(stamps)   # (the simulator's reliable keep_last 5 writer may overwrite one)
    assert seen and len(missing) <= 0.05 * len(seen), (len(missing), len(seen))
    for _, img in frames:
        assert (img.width, img.height, img.encoding, img.step) == (640, 480, "mono8", 640)
        assert len(img.data) == 640 * 480


def test_a_bag_with_images_replays_through_a_live_detector(recorded: Path, tmp_path: Path, procs) -> None:
    from geometry_msgs.msg import PoseArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from microdubins_ros.core.cdr import decode_pose_array
    bag = _read(recorded)
    image_stamps = {s for s, _ in bag[IMAGES]}
    truth_t = np.array([s for s, _ in bag[TRUTH]], dtype=float)
    truth_xy = np.array([[m.poses[0].position.x, m.poses[0].position.y] for _, m in bag[TRUTH]])
    moved = float(np.hypot(*(truth_xy[-1] - truth_xy[0])))
    assert moved > 0.5, f"the robot moved only {moved:.3f} m in the bag"

    cfg = _stack_nodes(yaml.safe_load(CONFIG.read_text()), {"camera_detector", "tracker_bridge"})
    got: list[tuple[int, np.ndarray]] = []
    lock = threading.Lock()

    def on_detections(data: bytes) -> None:
        stamp, _, poses = decode_pose_array(bytes(data))
        with lock:
            got.append((stamp, poses[:, :2].copy()))
    listener = PrivateNode("camera_replay_listener")
    listener.node.create_subscription(PoseArray, DETECTIONS, on_detections,
                                      QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    try:
        with Stack(cfg, tmp_path):
            assert listener.spin_until(lambda: listener.node.count_subscribers(IMAGES) > 0
                                       and listener.node.count_publishers(DETECTIONS) > 0, 30.0), "no detector"
            proc = procs.replay(str(recorded), "--discovery-wait", "8", "--disable-keyboard-controls")
            deadline = time.monotonic() + 60.0
            listener.spin_until(lambda: proc.poll() is not None, 60.0)
            rc, _, err = stop(proc, 0, timeout=max(1.0, deadline - time.monotonic()))
            end = time.monotonic() + 1.0
            while time.monotonic() < end:      # the last frames' detections
                listener.executor.spin_once(timeout_sec=0.02)
    finally:
        listener.close()
    assert rc == 0, err
    assert "not replaying" in err and DETECTIONS in err.split("not replaying", 1)[1].splitlines()[0], err
    assert IMAGES not in err.split("not replaying", 1)[1].splitlines()[0], err
    # the detector works on the newest frame (a loaded machine skips some): detections all along
    first, last = min(image_stamps), max(image_stamps)
    got_stamps = [stamp for stamp, _ in got]
    assert len(got) >= 20 and min(got_stamps) < first + 0.25 * (last - first) \
        and max(got_stamps) > last - 0.25 * (last - first), (len(got), len(image_stamps), err)
    errors = []
    for stamp, xy in got:
        assert stamp in image_stamps, f"a detection stamped {stamp} is no replayed image's stamp"
        assert len(xy) == 1, xy
        truth = [np.interp(stamp, truth_t, truth_xy[:, k]) for k in (0, 1)]
        errors.append(float(np.hypot(*(xy[0] - truth))))
    print(f"camera replay: {len(got)} detections of {len(image_stamps)} replayed frames, error median "
          f"{np.median(errors) * 1e3:.2f} mm, max {max(errors) * 1e3:.2f} mm")
    assert max(errors) <= TOLERANCE_M, sorted(errors)[-5:]


def test_with_only_the_detector_live_the_bags_detections_are_withheld(recorded: Path, tmp_path: Path,
                                                                      procs) -> None:
    """The detector alone (no tracker bridge) still makes a live stack: its output is not doubled."""
    cfg = _stack_nodes(yaml.safe_load(CONFIG.read_text()), {"camera_detector"})
    with Stack(cfg, tmp_path):
        watcher = PrivateNode("camera_replay_watch")
        try:
            assert watcher.spin_until(lambda: watcher.node.count_publishers(DETECTIONS) > 0, 30.0)
        finally:
            watcher.close()
        proc = procs.replay(str(recorded), "--discovery-wait", "6", "--disable-keyboard-controls",
                            "--playback-duration", "0.5")
        err = wait_for_line(proc, "not replaying", 30.0)
        rc, _, rest = stop(proc, 0, timeout=30.0)
    line = (err + rest).split("not replaying", 1)[1].splitlines()[0]
    assert rc == 0 and DETECTIONS in line and IMAGES not in line, err + rest
