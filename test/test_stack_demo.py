"""`microdubins demo`: the README's main job, as a user runs it (its own stack, own processes)."""
import json
import math
import re
from pathlib import Path

import pytest
import yaml

from helpers import microdubins, stack_config

pytestmark = pytest.mark.ros

STACK_TOPICS = {"/clock", "/robots/poses", "/robots/poses_at_events", "/robot1/pose", "/field",
                "/field/applied", "/plan", "/robot1/plan", "/diagnostics", "/robot1/goal"}


@pytest.mark.slow
def test_demo_json_runs_the_papers_example_and_records_it(tmp_path):
    r = microdubins("demo", "--json", "--quiet", "--output-dir", str(tmp_path), timeout=90)
    assert r.returncode == 0, r
    summary = json.loads(r.stdout)
    assert summary["goal"] == [4.0, 4.0] and summary["state"] == "arrived"
    assert abs(summary["T"] - 7.78) < 0.005 and summary["final_error"] < 1e-6
    assert summary["wall_time"] < 30.0
    bag, plot = Path(summary["bag"]), Path(summary["plot"])
    assert bag.parent == tmp_path and plot == bag.with_suffix(".png")
    assert (bag / "metadata.yaml").is_file() and plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    info = microdubins("bag", "info", str(bag))
    assert info.returncode == 0, info
    listed = set(re.findall(r"Topic: (\S+) \| Type", info.stdout))
    assert STACK_TOPICS <= listed, STACK_TOPICS - listed

    # The independent reader (rosbags) reads the demo's bag: the recorded goal and the last pose.
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(bag) as reader:
        goal = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()
                if c.topic == "/robot1/goal"]
        poses = [store.deserialize_cdr(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic == "/robots/poses"]
    assert [(g.point.x, g.point.y) for g in goal] == [(4.0, 4.0)]
    last = poses[-1].poses[0].position
    assert math.hypot(last.x - 4.0, last.y - 4.0) < 1e-6

    # What the plot draws: the exact switch points are where the plan's arcs meet.
    from microdubins_ros.bag.reader import BagReader
    from microdubins_ros.bag.trajectory import load_run, position_at
    with BagReader(bag) as reader:
        run = load_run(reader)
    assert run.names == ["robot1"] and run.field_source == "/field/applied"
    assert run.field_signs == [1, -1, 1, -1, 1, -1, 0]          # p = 3: six arcs, then off
    assert abs(run.field_times[-1] - summary["T"]) < 1e-6       # off exactly at T
    assert len(run.switch_points[0]) == 5 and run.plans and run.plans[0][0] == "/robot1/plan"
    end = position_at(run, 0, run.field_times[-1])              # exact pose sample at field-off
    assert math.hypot(end[0] - 4.0, end[1] - 4.0) < 1e-6


def test_demo_with_another_config(tmp_path):
    cfg = stack_config()
    cfg["launch"]["demo"] = {"goal": [-2.0, 3.0], "timeout": 60.0}
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(cfg))
    r = microdubins("demo", "--config", str(path), "--no-record", timeout=90)
    assert r.returncode == 0, r
    assert "state arrived" in r.stdout and "goal (-2, 3)" in r.stdout and "bag:" not in r.stdout


def test_demo_refuses_an_output_folder_it_cannot_create(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    r = microdubins("demo", "--output-dir", str(blocker / "sub"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "cannot create output folder" in r.stderr
