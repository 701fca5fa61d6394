"""Bad launch configurations (issue items 7-9, and issue 23 items 6-7): one line naming the problem,
no traceback from any process, no respawn loop, a non-zero exit and nothing left running.

All cases are launched at once, each on its own ROS domain (so they cannot see each other),
and the tests read their outcomes.
"""
from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from helpers import PYTHON, ROOT, alive, children_of, ros_env, stack_config

pytestmark = pytest.mark.ros

#: Simulator-side errors need no planner process (it costs a scipy import per case); the planner
#: stays in the other cases, where the launcher stops it while it may still be importing.
SIM_ONLY = {"nodes": {"planner": {"enabled": False}}}
SAME = [0.0]  # one list for two parameters: yaml.safe_dump writes it as an anchor and an alias
CASES = {
    # item 7: a planner configuration error, or an unknown module, with respawn: true
    "planner-unknown-robot": ({"planner": {"active_robot": "robotX"}}, "active_robot: unknown robot 'robotX'"),
    "planner-p-out-of-range": ({"planner": {"p": 100}}, "parameter p:"),
    "planner-p-not-a-number": ({"planner": {"p": "three"}}, "parameter p:"),
    "unknown-module": ({"nodes": {"planner": {"module": "microdubins_ros.nodes.plannr", "respawn": True}}},
                       "no Python module named 'microdubins_ros.nodes.plannr'"),
    # item 8: bad values of every kind
    "x-not-a-number": ({"shared": {"robot_x": "zero"}}, "parameter robot_x:"),
    "publish-rate-zero": ({"simulator": {"publish_rate": 0.0}, **SIM_ONLY}, "parameter publish_rate:"),
    "negative-radius": ({"shared": {"robot_radius": [-1.0]}, **SIM_ONLY},
                        "robot_radius and robot_charge_to_mass must be > 0"),
    "duplicate-names": ({"shared": {"robot_names": ["a", "a"], "robot_x": [0.0, 1.0], "robot_y": [0.0, 0.0],
                                    "robot_yaw": [0.0, 0.0]}, **SIM_ONLY}, "robot_names must be unique"),
    "nan-position": ({"shared": {"robot_x": [float("nan")]}, **SIM_ONLY}, "robot_x must be finite"),
    "unknown-simulator-module": ({"nodes": {"simulator": {"module": "no_such_simulator"}}},
                                 "no Python module named 'no_such_simulator'"),
    # item 9: per-robot lists with one entry for two robots
    "short-robot-x": ({"shared": {"robot_names": ["robot1", "robot2"], "robot_x": [0.0], "robot_y": [0.0, 1.0],
                                  "robot_yaw": [0.0, 0.0]}, **SIM_ONLY}, "robot_x has 1 entries for 2 robots"),
    # issue 23 item 6: names no node declares, a module that is not a node, empty lists, aliases
    "unknown-node-block": ({"blocks": {"planer": {"ros__parameters": {"p": 3}}}},
                           "parameter block 'planer' names no node of launch.nodes (did you mean 'planner'?)"),
    "unknown-parameter": ({"planner": {"pp": 3}}, "node planner declares no parameter 'pp' (did you mean 'p'?)"),
    "misspelt-parameter": ({"planner": {"goal_tolerence": 0.01}},
                           "declares no parameter 'goal_tolerence' (did you mean 'goal_tolerance'?)"),
    "not-a-node-module": ({"nodes": {"planner": {"module": "this", "respawn": True}}},
                          "this is not a node module: it ran to its end without starting ROS"),
    "empty-robot-names": ({"shared": {"robot_names": []}, **SIM_ONLY}, "parameter robot_names: an empty list"),
    "planner-empty-robot-x": ({"planner": {"robot_x": []}}, "parameter robot_x: an empty list"),
    "yaml-aliases": ({"shared": {"robot_x": SAME, "robot_y": SAME}}, "YAML aliases (*name) are not allowed"),
    # issue 23 item 7: an empty frame, a value too long
    "planner-empty-frame": ({"planner": {"frame_id": ""}}, "parameter frame_id: must not be empty"),
    "simulator-huge-frame": ({"simulator": {"frame_id": "m" * 5000}, **SIM_ONLY},
                             "parameter frame_id: 5000 characters, at most 4096"),
}


def config(case: dict) -> dict:
    cfg = stack_config(simulator=case.get("simulator"), planner=case.get("planner"), **case.get("shared", {}))
    cfg["launch"]["nodes"]["planner"].update({"respawn": True, "respawn_delay": 0.1})
    for name, settings in case.get("nodes", {}).items():
        cfg["launch"]["nodes"][name].update(settings)
    cfg.update(case.get("blocks", {}))
    return cfg


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, tuple[int | None, str, list[int]]]:
    """(exit status, output, launched node pids still alive at the end) of every case."""
    base = 101 + int(os.environ["ROS_DOMAIN_ID"]) % 100
    runs = {}
    for k, (name, (case, _)) in enumerate(CASES.items()):
        folder = tmp_path_factory.mktemp(name)
        path = folder / "launch.yaml"
        path.write_text(yaml.safe_dump(config(case)))
        log = open(folder / "out.log", "wb")
        proc = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "launch", str(path)], stdout=log,
                                stderr=subprocess.STDOUT, env=ros_env(ROS_DOMAIN_ID=str((base + k) % 200 + 1)),
                                cwd=ROOT, start_new_session=True)
        runs[name] = (proc, log, folder / "out.log", set())
    deadline = time.monotonic() + 60
    try:
        while any(p.poll() is None for p, *_ in runs.values()) and time.monotonic() < deadline:
            for proc, _, _, kids in runs.values():
                if proc.poll() is None:
                    kids.update(children_of(proc.pid))
            time.sleep(0.05)
        yield {name: (proc.poll(), Path(path).read_text(errors="replace"), [p for p in kids if alive(p)])
               for name, (proc, _, path, kids) in runs.items()}
    finally:
        for proc, log, _, kids in runs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, 9)
            proc.wait()
            log.close()
            for pid in kids:
                if alive(pid):
                    os.kill(pid, 9)


@pytest.mark.parametrize("name", list(CASES))
def test_a_bad_configuration_is_one_line_and_a_non_zero_exit(outcomes, name):
    code, out, left = outcomes[name]
    says = CASES[name][1]
    assert code == 2, out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out
    problem = [line for line in out.splitlines() if says in line]
    assert len(problem) == 1, out                    # the one line naming the parameter or module
    assert "respawning" not in out, out              # a refused configuration is never respawned
    assert left == [], out                           # nothing left running
