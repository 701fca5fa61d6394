"""Fleet goals through the stack: config/fleet3.yaml's demo, /<name>/plan per robot, bad goals, the CLI.

One stack (fleet3, sped up) serves the whole module; every wait is on a condition.
"""
from __future__ import annotations

import io
import json
import math
import time
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np
import pytest
import yaml

from helpers import microdubins, ready_stack, wait_until
from microdubins_ros import cli
from microdubins_ros.commands.demo import fleet_demo, fleet_settings, summary_lines
from microdubins_ros.core.execution import (
    PlanningError,
    PlanningProcess,
    Request,
    fleet_goal_error,
    problem_for,
    request_error,
    target_errors,
)
from microdubins_ros.launch import load_config

ROOT = Path(__file__).resolve().parent.parent
FLEET3 = ROOT / "config" / "fleet3.yaml"
NAMES = ["robot1", "robot2", "robot3"]
RADIUS = 1.0  # every robot of fleet3
STARTS = [(0.0, 0.0), (3.0, 0.0), (6.0, 0.0)]


# -- ROS-free: what the planner node asks the core planner --------------------------------------
def test_a_fleet_request_is_one_problem_with_free_robots_as_nan_rows():
    starts = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [6.0, 0.0, 0.0]])
    req = Request("fleet", (2, 0), None, "g", targets=((7.0, 2.5), (2.0, 2.0)))
    problem = problem_for(req, starts, np.ones(3), np.array([0.7, 1.0, 1.4]), 1.0)
    assert problem.kind == "fleet" and problem.n == 3
    assert problem.goals[0].tolist() == [2.0, 2.0] and problem.goals[2].tolist() == [7.0, 2.5]
    assert np.all(np.isnan(problem.goals[1])) and problem.targeted.tolist() == [True, False, True]
    pos = np.array([[2.0, 2.0], [9.0, 9.0], [7.0, 3.5]])
    assert target_errors(req, pos).tolist() == [1.0, 0.0] and request_error(req, pos) == 1.0
    assert "2 poses for 3 robots" in fleet_goal_error(np.zeros((2, 2)), NAMES)
    assert "robot2 is not finite" in fleet_goal_error(np.array([[0, 0], [np.nan, 1], [0, 0]]), NAMES)
    assert fleet_goal_error(np.zeros((3, 2)), NAMES) is None


def test_the_planning_process_reports_what_the_planner_refuses():
    planning = PlanningProcess()
    try:
        starts = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0]])
        req = Request("fleet", (0, 1), None, "g", targets=((2.0, 2.0), (4.0, -2.0)))
        with pytest.raises(PlanningError, match="same rate"):  # equal q/m, inconsistent targets
            planning.plan_request(req, starts, np.ones(2), np.ones(2), "auto", 1.0, 1.0)
    finally:
        planning.close()


@pytest.mark.ros
def test_goal_fleet_with_a_bad_argument_exits_2_with_one_line():
    for args, says in [(["--fleet", "1", "2", "3"], "x y pairs"), (["--fleet", "1", "inf"], "finite"),
                       (["1", "2", "--fleet", "3", "4"], "one or the other")]:
        err = io.StringIO()
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            try:
                code = cli.main(["goal", *args])
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code
        lines = err.getvalue().splitlines()
        assert code == 2 and len(lines) == 1 and says in lines[0], (args, code, err.getvalue())


# -- the stack ---------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fleet_stack(tmp_path_factory):
    """config/fleet3.yaml at 20x real time (the lead of the other stack tests), and a client of it."""
    cfg = yaml.safe_load(FLEET3.read_text())
    cfg["simulator"]["ros__parameters"].update(real_time_factor=20.0, publish_rate=100.0)
    cfg["planner"]["ros__parameters"].update(command_lead_time=1.0)
    with ready_stack(cfg, tmp_path_factory.mktemp("fleet_stack"), "fleet_test_client") as running:
        yield running


@pytest.fixture(scope="module")
def demo(fleet_stack):
    """The fleet demo of config/fleet3.yaml, driven on the module's stack: its summary."""
    stack, client = fleet_stack
    return fleet_demo(client, load_config(stack.config_path), time.monotonic() + 60.0)


@pytest.mark.ros
def test_demo_puts_every_robot_on_its_target_and_the_verdict_has_t_bound_gap(fleet_stack, demo):
    stack, client = fleet_stack
    assert demo["state"] == "arrived", (demo, stack.log()[-3000:])
    assert demo["robots"] == NAMES and demo["targets"] == [list(t) for t in fleet_settings(load_config(FLEET3))]
    assert len(demo["final_errors"]) == 3 and max(demo["final_errors"]) < 1e-6 * RADIUS, demo
    verdict = client.verdict(demo["goal_id"], 1.0)
    assert verdict["kind"] == "fleet" and {"T", "lower_bound", "gap"} <= set(verdict), verdict
    T, bound, gap = (float(verdict[k]) for k in ("T", "lower_bound", "gap"))
    assert math.isfinite(T) and T > 0 and T == demo["T"]
    if math.isfinite(bound):  # the certificate may not finish within fleet_time_limit (then nan)
        assert 0 < bound <= T * (1 + 1e-9) and abs(gap - (T / bound - 1)) < 1e-9
    assert [float(e) for e in verdict["final_errors"].split(",")] == pytest.approx(demo["final_errors"], abs=1e-9)
    lines = summary_lines(demo)
    assert lines[0].startswith("state arrived: T = ") and len(lines) == 4
    assert all(line.startswith(f"{n}: final error ") for n, line in zip(NAMES, lines[1:], strict=False))

    # Planning (up to fleet_time_limit) ran beside the executor: the 1 Hz status kept coming.
    planning = [d for d in client.diagnostics if d.get("goal_id") == demo["goal_id"] and d["state"] == "planning"]
    planning_s = float(verdict["planning_ms"]) / 1e3
    assert len(planning) >= math.floor(planning_s), (len(planning), planning_s)


@pytest.mark.ros
def test_every_robot_gets_its_plan(fleet_stack, demo):
    from nav_msgs.msg import Path as PathMsg

    from microdubins_ros.nodes import qos
    _, client = fleet_stack
    got: dict[str, PathMsg] = {}
    for name in NAMES:  # latched: the demo's paths arrive on subscribing (kept: the client spins)
        client.node.create_subscription(PathMsg, f"/{name}/plan", lambda m, n=name: got.__setitem__(n, m), qos.PLAN)
    assert wait_until(lambda: len(got) == 3, 10.0), sorted(got)
    for name, target in zip(NAMES, demo["targets"], strict=True):
        poses = got[name].poses
        assert got[name].header.frame_id == "map" and len(poses) > 2
        end = poses[-1].pose.position
        assert math.hypot(end.x - target[0], end.y - target[1]) < 1e-6 * RADIUS, name


@pytest.mark.ros
def test_a_bad_fleet_goal_is_reported_and_the_planner_keeps_serving(fleet_stack, demo):
    stack, client = fleet_stack
    planner = stack.node_pid("planner")
    for targets, frame, says in [([(1.0, 1.0), (2.0, 2.0)], "map", "2 poses for 3 robots"),
                                 ([(1.0, 1.0)] * 3, "odom", "frame"),
                                 ([(1.0, 1.0), (math.nan, 2.0), (3.0, 3.0)], "map", "not finite")]:
        verdict = client.verdict(client.send_fleet_goal(targets, frame_id=frame), 10.0)
        assert verdict is not None and verdict["state"] == "failed" and says in verdict["reason"], verdict
        assert verdict["kind"] == "fleet"

    # A good fleet goal afterwards, through the command line: every robot back to its start.
    flat = [str(v) for xy in STARTS for v in xy]
    r = microdubins("goal", "--fleet", *flat, "--wait", "--timeout", "60", timeout=90)
    assert r.returncode == 0, (r.stdout, r.stderr, stack.log()[-3000:])
    verdict = json.loads(r.stdout)
    assert verdict["state"] == "arrived" and verdict["kind"] == "fleet", verdict
    assert max(float(e) for e in verdict["final_errors"].split(",")) < 1e-6 * RADIUS, verdict
    assert stack.node_pid("planner") == planner  # the same process served all of them
