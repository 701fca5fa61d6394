"""Campaigns from pixels: the closed-loop runner on config/camera_sim.yaml (issue 21 on issue 18's rig).

The simulator renders mono8 frames, the camera detector finds the robots in them, the tracker
bridge and the planner run on its detections, all without ROS.  That the runner renders and
detects with the nodes' own settings: test_closed_loop_ros.py.
"""
from __future__ import annotations

import math
import textwrap
from pathlib import Path

import pytest

from microdubins_ros.commands.trials import load_campaign
from microdubins_ros.core.campaign import WALL_COLUMNS, CampaignError, run_trial

#: camera_sim as shipped (30 Hz 640x480 frames, 66 ms latency, smear, noise, specks; coil lag, q/m
#: error; the view as the planner's workspace), goals 2-4 R inside the view.
PIXELS = """\
name: pixels
base: camera_sim
trials: %d
seeds: [2]
goals:
  random: {min: 2.0, max: 4.0, unit: R, box: 5.5}
timeout: 120.0
"""


def campaign(tmp: Path, text: str):
    path = tmp / "c.yaml"
    path.write_text(textwrap.dedent(text))
    return load_campaign(str(path))


def strip(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in WALL_COLUMNS}


@pytest.mark.slow
def test_trials_from_pixels_arrive_and_repeat(tmp_path):
    camp = campaign(tmp_path, PIXELS % 3)
    assert camp.specs[0].detector and camp.specs[0].tracker
    rows = [run_trial(s) for s in camp.specs]
    tol = 0.05  # camera_sim's goal_tolerance [m]
    arrived = [r for r in rows if r["verdict"] == "arrived"]
    assert len(arrived) >= 2, rows
    for r in arrived:  # the true error once at rest, not only the planner's (from its detections)
        assert r["final_error_m"] <= tol and r["reported_error_m"] <= tol, r
        assert math.isfinite(r["T_s"]) and r["sim_s"] > 1.0
    assert len({r["goal_x"] for r in rows}) == 3
    assert strip(run_trial(camp.specs[0])) == strip(rows[0])  # the same seeds: the same row


def test_a_sweep_over_the_pixel_noise(tmp_path):
    camp = campaign(tmp_path, PIXELS % 1 + "sweep:\n  camera_pixel_noise: [0.0, 25.0]\n")
    assert [s.blocks["simulator"]["camera_pixel_noise"] for s in camp.specs] == [0.0, 25.0]
    a, b = (run_trial(s) for s in camp.specs)
    assert a["goal_x"] == b["goal_x"]  # common random numbers: the same goal at each point
    assert a["camera_pixel_noise"] == 0.0 and b["camera_pixel_noise"] == 25.0
    assert a["final_error_m"] != b["final_error_m"]  # the noise reaches the frames
    assert a["verdict"] == "arrived" and b["verdict"] == "arrived", (a, b)


def test_the_detectors_parameters_are_reachable_and_checked(tmp_path):
    camp = campaign(tmp_path, PIXELS % 1 + "sweep:\n  camera_detector.adaptive_offset: [10.0, 30.0]\n")
    assert [s.blocks["camera_detector"]["adaptive_offset"] for s in camp.specs] == [10.0, 30.0]
    with pytest.raises(CampaignError, match="camera_detector: polarity must be one of dark, light"):
        campaign(tmp_path, PIXELS % 1 + "set:\n  camera_detector: {polarity: sideways}\n")
    with pytest.raises(CampaignError, match=r"camera_detector.opening = 99 is out of range \[0, 50\]"):
        campaign(tmp_path, PIXELS % 1 + "sweep:\n  opening: [1, 99]\n")
    with pytest.raises(CampaignError, match="camera_rate and camera_image_rate are both > 0"):
        campaign(tmp_path, PIXELS % 1 + "set:\n  simulator: {camera_rate: 30.0}\n")


def test_rendered_frames_need_the_detector(tmp_path):
    """A base config that renders frames but runs no camera detector: the planner would get no poses."""
    cam = (Path(__file__).resolve().parent.parent / "config" / "camera_sim.yaml").read_text()
    (tmp_path / "base.yaml").write_text(cam.replace("""    camera_detector:
      module: microdubins_ros.nodes.camera_detector
      enabled: true""", """    camera_detector:
      module: microdubins_ros.nodes.camera_detector
      enabled: false"""))
    with pytest.raises(CampaignError, match="the camera detector is not enabled"):
        campaign(tmp_path, (PIXELS % 1).replace("base: camera_sim", "base: base.yaml"))
