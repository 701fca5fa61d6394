"""Live parameter values a running node refuses (issue 23, item 7): an empty frame id (the old
planner took ``param set planner frame_id "''"`` and then failed every goal), a 3 MB string and
an array of more than ``MAX_ARRAY`` entries.  Each set is refused with the reason, the value
stays, the node keeps answering, and the next goal still arrives.  One stack for the module.
Also a params file rcl cannot parse, given to a node started alone: one FATAL line, exit 2.
"""
from __future__ import annotations

import json
import subprocess

import pytest

from helpers import PYTHON, ROOT, microdubins, ready_stack, ros_env, stack_config
from microdubins_ros.commands.param import ParamClient
from microdubins_ros.nodes.parameters import MAX_ARRAY, MAX_STRING

pytestmark = [pytest.mark.ros, pytest.mark.slow]
TIMEOUT = 30.0


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("parameter_values")
    with ready_stack(stack_config(), tmp, "parameter_values_test") as (running, client):
        params = {name: ParamClient(client.node, name, TIMEOUT) for name in ("planner", "simulator")}
        yield running, client, params
        for p in params.values():
            p.close()


def test_param_set_of_an_empty_frame_is_refused_and_goals_still_arrive(stack):
    running, client, params = stack
    out = microdubins("param", "set", "planner", "frame_id", "''", timeout=90)
    assert out.returncode == 1, (out.stdout, out.stderr)
    assert out.stdout.strip() == "Setting parameter failed: parameter frame_id: must not be empty", out.stdout
    for node in ("planner", "simulator"):
        ok, why = params[node].set("frame_id", "   ")
        assert not ok and why == "parameter frame_id: must not be empty", why
        assert params[node].get("frame_id").string_value == "map"
    got = microdubins("goal", "1", "1", "--wait", timeout=90)
    assert got.returncode == 0, (got.stdout, got.stderr, running.log()[-3000:])
    assert json.loads(got.stdout)["state"] == "arrived"


def test_a_3_mb_string_and_a_too_long_array_are_refused(stack):
    _, _, params = stack
    ok, why = params["simulator"].set("frame_id", "m" * 3_000_000)
    assert not ok and why == f"parameter frame_id: 3000000 characters, at most {MAX_STRING}", why[:200]
    assert params["simulator"].get("frame_id").string_value == "map"
    ok, why = params["planner"].set("fleet_robots", ["robot1"] * (MAX_ARRAY + 1))
    assert not ok and why == f"parameter fleet_robots: {MAX_ARRAY + 1} entries, at most {MAX_ARRAY}", why[:200]
    ok, why = params["planner"].set("frame_id", "map")  # an ordinary set still works
    assert ok, why


def test_a_params_file_rcl_cannot_parse_is_one_fatal_line_and_exit_2(tmp_path):
    """A node started without the launcher on a params file with aliases (rcl's parser has none):
    the old node died in rclpy.init with an RCLError traceback (exit 1, so a launcher respawned it)."""
    params = tmp_path / "params.yaml"
    params.write_text("planner:\n  ros__parameters:\n    robot_x: &x [0.0]\n    robot_y: *x\n")
    out = subprocess.run([PYTHON, "-m", "microdubins_ros.nodes.planner", "--ros-args", "--params-file", str(params)],
                         cwd=ROOT, env=ros_env(), capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out
    assert "Traceback" not in out.stderr + out.stdout, out.stderr
    fatal = [line for line in out.stderr.splitlines() if "[FATAL]" in line]
    assert len(fatal) == 1 and "Couldn't parse params file" in fatal[0] and "aliasing" in fatal[0], out.stderr
