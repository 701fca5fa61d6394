"""config/rig.yaml, the starting point for a real rig: planner + camera detector + tracker bridge +
field driver, no simulator, system time; its parameters are ones the nodes declare, and it runs
(the driver on a pty)."""
from __future__ import annotations

import dataclasses
import signal

import pytest
import yaml
from test_field_driver import FakeDevice

from helpers import ROOT, Stack, wait_until
from microdubins_ros.launch import bundled_config, load_config
from microdubins_ros.nodes.camera_detector import CameraDetectorParameters
from microdubins_ros.nodes.field_driver import FieldDriverParameters
from microdubins_ros.nodes.planner import PlannerParameters
from microdubins_ros.nodes.tracker_bridge import TrackerBridgeParameters

pytestmark = pytest.mark.ros

RIG = ROOT / "config" / "rig.yaml"
DECLARED = {"planner": PlannerParameters, "camera_detector": CameraDetectorParameters,
            "tracker_bridge": TrackerBridgeParameters, "field_driver": FieldDriverParameters}
ROS_OWN = {"use_sim_time"}


def test_rig_config_parses_and_starts_the_rig_nodes_only():
    cfg = load_config(RIG)
    assert [n.name for n in cfg.enabled] == ["planner", "camera_detector", "tracker_bridge", "field_driver"]
    assert all(n.module == f"microdubins_ros.nodes.{n.name}" for n in cfg.enabled)
    assert "simulator" not in {n.name for n in cfg.nodes}
    for name, cls in DECLARED.items():
        params = cfg.node_params(name)
        assert params["use_sim_time"] is False, name
        own = set((cfg.params.get(name) or {}).get("ros__parameters", {}))
        fields = {f.name for f in dataclasses.fields(cls)}
        assert own - ROS_OWN <= fields, (name, own - ROS_OWN - fields)  # no typo goes unnoticed
    planner, tracker, driver = (cfg.node_params(n) for n in ("planner", "tracker_bridge", "field_driver"))
    assert cfg.node_params("camera_detector")["detections_topic"] == tracker["detections_topic"]
    assert planner["min_dwell"] > 0 and planner["coil_time_constant"] > 0
    assert tracker["coil_time_constant"] == planner["coil_time_constant"]
    assert planner["field_magnitude"] < driver["max_field"]
    assert driver["port"].startswith("/dev/")
    assert bundled_config("rig.yaml").resolve() == RIG.resolve()  # shipped like the other configs


def test_rig_config_runs_with_the_driver_on_a_pty(tmp_path):
    """The rig's nodes start from the file as given (only the port changed); the driver activates on
    the pty and writes field 0 when the launcher is interrupted."""
    cfg = yaml.safe_load(RIG.read_text())
    dev = FakeDevice(ack=False)
    cfg["field_driver"]["ros__parameters"]["port"] = dev.path
    try:
        with Stack(cfg, tmp_path) as stack:
            assert wait_until(lambda: "active: applying" in stack.log(), 30), stack.log()
            assert wait_until(lambda: all(stack.node_pids(f"microdubins_ros.nodes.{n} ") for n in DECLARED), 10), \
                stack.log()
            i, _ = dev.wait_line("BZ 0.000000e+00", 0, 10.0)  # activation writes field 0 first
            assert stack.interrupt(15.0, signal.SIGINT) == 0, stack.log()
            dev.wait_line("BZ 0.000000e+00", i + 1, 5.0)  # and the shutdown once more (read by a thread)
            log = stack.log()
        assert "Traceback" not in log and "FATAL" not in log, log
    finally:
        dev.close()
