"""The command-line tools against a running stack, and their argument errors (exit 2)."""
import json

import pytest

from helpers import Stack, microdubins, stack_config, wait_ready

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """One stack for the module, both nodes up before any tool runs (no client left in the graph)."""
    with Stack(stack_config(), tmp_path_factory.mktemp("cli")) as st:
        wait_ready(st)
        yield st


@pytest.mark.parametrize("args, words", [
    (["goal"], "required"),
    (["goal", "x", "1"], "not a number"),
    (["goal", "1", "inf"], "finite"),
    (["goal", "1", "2", "--timeout", "-3"], "> 0"),
    (["echo"], "required"),
    (["launch", "/nonexistent/launch.yaml"], "cannot read"),
    (["demo", "--config", "/nonexistent/launch.yaml"], "cannot read"),
    (["nosuchcommand"], "invalid choice"),
])
def test_bad_arguments_exit_2_with_one_line(args, words):
    r = microdubins(*args, timeout=30)
    assert r.returncode == 2, r
    assert "Traceback" not in r.stderr and words in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) <= 2  # argparse adds a usage line at most


@pytest.mark.slow
def test_goal_wait_exits_0_on_arrival_and_1_on_failure(stack):
    r = microdubins("goal", "2", "3", "--wait", "--timeout", "30")
    assert r.returncode == 0, (r, stack.log())
    verdict = json.loads(r.stdout)
    assert verdict["state"] == "arrived" and float(verdict["final_error"]) < 1e-6
    r = microdubins("goal", "1000", "0", "--wait", "--timeout", "30")  # out of reach for p = 3
    assert r.returncode == 1 and json.loads(r.stdout)["state"] == "failed", r
    r = microdubins("goal", "1", "1", "--robot", "robot1", "--wait", "--timeout", "30")
    assert r.returncode == 0, r
    r = microdubins("goal", "1", "1", "--robot", "ghost", "--wait", "--timeout", "30")
    assert r.returncode == 1 and "unknown robot 'ghost'" in r.stderr, r


def test_rendezvous_request_needs_two_robots(stack):
    r = microdubins("rendezvous-request", "--wait", "--timeout", "20")
    assert r.returncode == 1 and "at least two robots" in r.stderr, r


@pytest.mark.slow
def test_topics_lists_names_and_types(stack):
    r = microdubins("topics", "-t", "--wait", "6")  # discovery of every endpoint can take seconds under load
    assert r.returncode == 0, r
    lines = set(r.stdout.splitlines())
    for line in ["/clock [rosgraph_msgs/msg/Clock]", "/robots/poses [geometry_msgs/msg/PoseArray]",
                 "/field [sensor_msgs/msg/MagneticField]", "/diagnostics [diagnostic_msgs/msg/DiagnosticArray]",
                 "/goal_pose [geometry_msgs/msg/PoseStamped]", "/robot1/pose [geometry_msgs/msg/PoseStamped]",
                 "/plan [nav_msgs/msg/Path]"]:
        assert line in lines, (r.stdout, stack.log()[-2000:])


def test_echo_once_prints_yaml(stack):
    r = microdubins("echo", "/robots/poses", "--once")
    assert r.returncode == 0, r
    out = r.stdout
    assert "header:" in out and "frame_id: map" in out and "poses:" in out and "orientation:" in out
    assert out.rstrip().endswith("---")
    r = microdubins("echo", "robot1/pose", "--once")
    assert r.returncode == 0 and "position:" in r.stdout
    r = microdubins("echo", "/no_such_topic", "--once", "--wait", "0.5")
    assert r.returncode == 2 and "not found" in r.stderr

