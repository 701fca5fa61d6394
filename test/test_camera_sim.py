"""config/camera_sim.yaml: the loop closed from pixels (issue 18, item 4).

The simulator renders the camera, the detector turns its frames into detections, the tracker
bridge into poses, the planner into field commands; a goal must arrive on the ground truth, not
only on the estimate, and a goal outside the camera's view (the planner's workspace) fails.
"""
from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers import ROOT, PrivateNode, ready_stack, wait_until

CONFIG = ROOT / "config" / "camera_sim.yaml"
R = 1.0


@pytest.fixture(scope="module")
def camera_stack(tmp_path_factory):
    """The shipped config (the recorder off, nothing else changed), a client and the ground truth."""
    from geometry_msgs.msg import PoseArray

    from microdubins_ros.core.cdr import decode_pose_array
    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.client import spin_in_background
    cfg = yaml.safe_load(CONFIG.read_text())
    listener = PrivateNode("camera_sim_listener")
    truth: dict[str, np.ndarray] = {}
    lock = threading.Lock()

    def on_truth(data: bytes) -> None:
        _, _, p = decode_pose_array(data)
        with lock:
            truth["xy"] = p[:, :2].copy()
    listener.node.create_subscription(PoseArray, "/robots/ground_truth", on_truth, qos.STATE, raw=True)
    thread = spin_in_background(listener.executor, listener.context)

    def ground_truth() -> np.ndarray:
        with lock:
            return truth["xy"].copy()
    try:
        with ready_stack(cfg, tmp_path_factory.mktemp("camera_sim"), "camera_sim_client") as (stack, client):
            assert wait_until(lambda: "xy" in truth, 30.0), stack.log()[-3000:]
            yield stack, client, ground_truth
    finally:
        listener.close()
        thread.join(5)


@pytest.mark.ros
@pytest.mark.slow
def test_a_goal_from_pixels_arrives_on_the_ground_truth(camera_stack) -> None:
    stack, client, ground_truth = camera_stack
    goal = (3.0, 3.0)
    gid = client.send_goal(*goal, robot="robot1")
    verdict = client.verdict(gid, 150.0)
    assert verdict is not None and verdict["state"] == "arrived", (verdict, stack.log()[-4000:])
    truth = ground_truth()[0]  # the robot is at rest at the plan's end (field off)
    error = float(np.hypot(*(truth - np.array(goal))))
    print(f"camera_sim: estimate error {verdict['final_error']} m, ground truth {error:.4g} m from the goal")
    assert error <= 0.05 * R, (truth, verdict)


@pytest.mark.ros
def test_a_goal_outside_the_cameras_view_fails_with_the_reason(camera_stack) -> None:
    stack, client, _ = camera_stack
    gid = client.send_goal(7.0, 0.0, robot="robot1")
    verdict = client.verdict(gid, 60.0)
    assert verdict is not None and verdict["state"] == "failed", verdict
    assert "outside the workspace" in verdict.get("reason", ""), verdict


def test_the_config_keeps_the_workspace_inside_the_cameras_view() -> None:
    """The planner's workspace lies inside what the shared camera model sees (so a robot it steers
    is never out of sight), and the camera sees at least [-6, 6] x [-6, 6] m."""
    from microdubins_ros.nodes.parameters import CameraViewParameters
    cfg = yaml.safe_load(CONFIG.read_text())
    shared = cfg["/**"]["ros__parameters"]
    names = set(CameraViewParameters.__dataclass_fields__)
    camera = CameraViewParameters(**{k: v for k, v in shared.items() if k in names}).plane_camera()
    x0, y0, x1, y1 = cfg["planner"]["ros__parameters"]["workspace"]
    assert x0 <= -6 and y0 <= -6 and x1 >= 6 and y1 >= 6
    corners = np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]], dtype=float)
    assert camera.in_view(corners).all(), camera.to_pixel(corners)
    assert Path(CONFIG).is_file()
