"""The ROS-free closed-loop runner against the live stack (issue 21), and its parameter tables
against the nodes' declarations.

Exact agreement: one seeded trial (coil lag 20 ms, a 10 % q/m error drawn from the seed, goals
planned from rest, open loop) gives the same verdicts, T and true final errors in
``core.closed_loop`` and through the live nodes: from rest the plan does not depend on when it
starts, so the live stack's timing (DDS delivery, the ticks of a wall-clock simulator, the
planning time) cannot show, but for the stamps' nanoseconds: the plan starts at another
instant (live, after the planning's wall time), and each command's stamp is rounded to 1 ns
there, so a switch may move by up to 1 ns against the runner's, which moves a robot by at most
2 v · 1 ns (v = R (q/m) |B|, its speed) per command.  Measured: 0 to 2.5e-9 m (the bound here:
2.2e-9 m a command, 2.0e-8 and 2.9e-8 m for these goals' 9 and 13 commands).
Closed loop on a camera (noise, latency, dropout, the tracker
bridge) the timing does show: which frames the tracker has taken when the planner plans, and
the instants of its checks.  ``test_rig_trials_agree_within_the_measured_bound`` runs three such
goals both ways and bounds the difference (docs/campaigns.md#agreement-with-the-live-stack);
``test_pixel_trials_agree_within_the_measured_bound`` does the same from rendered frames
(config/camera_sim.yaml: the camera detector's processing time shows too).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from helpers import GroundTruthLog, ready_stack, stack_config, wait_until
from microdubins_ros.core.closed_loop import FIELD_DEPTH, ClosedLoop
from microdubins_ros.core.rig_settings import CAMERA_DETECTOR, PLANNER, SIMULATOR, TRACKER, rig_from_blocks

pytestmark = pytest.mark.ros

GOALS = [(3.0, 2.0), (0.5, 5.0), (-2.0, 1.0)]


def test_the_runner_reads_the_nodes_parameters():
    """Every parameter the runner models has the node's name, default and range (no drift)."""
    from microdubins_ros.nodes import qos
    from microdubins_ros.nodes.camera_detector import CameraDetectorParameters
    from microdubins_ros.nodes.planner import PlannerParameters
    from microdubins_ros.nodes.simulator import SimulatorParameters
    from microdubins_ros.nodes.tracker_bridge import TrackerBridgeParameters
    assert FIELD_DEPTH == qos.FIELD_DEPTH
    for table, cls in ((SIMULATOR, SimulatorParameters), (PLANNER, PlannerParameters),
                       (TRACKER, TrackerBridgeParameters), (CAMERA_DETECTOR, CameraDetectorParameters)):
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for name, (default, lo, hi) in table.items():
            f = fields[name]
            declared = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
            assert declared == default and type(declared) is type(default), (cls.__name__, name)
            if lo is not None:
                assert f.metadata["range"] == (lo, hi), (cls.__name__, name)



def test_the_runner_renders_and_detects_as_the_nodes_do():
    """config/camera_sim.yaml: the runner's camera, renderer (frames bit for bit, the start-up frame
    included) and detector (settings, pixel -> map) are those the nodes build from the same values."""
    import yaml

    from microdubins_ros.core.camera import Scene, render_scene, warm_up
    from microdubins_ros.nodes.camera_detector import CameraDetectorParameters
    from microdubins_ros.nodes.simulator import SimulatorParameters
    cfg = yaml.safe_load(open(Path(__file__).resolve().parent.parent / "config" / "camera_sim.yaml"))
    blocks = {k: v["ros__parameters"] for k, v in cfg.items() if k != "launch"}
    rig = rig_from_blocks(blocks, True, True)

    def node_params(cls, node):
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in {**blocks["/**"], **blocks.get(node, {})}.items() if k in names})
    sim = node_params(SimulatorParameters, "simulator")
    det = node_params(CameraDetectorParameters, "camera_detector")
    fleet = sim.fleet()
    assert rig.camera == sim.camera() and rig.simulator["camera_exposure"] == sim.camera_exposure
    ours, theirs = rig.renderer(), sim.renderer(sim.body_radius(fleet))
    scene = Scene(np.array([[1.0, -2.0, 0.3]]), np.array([1.5]), np.ones(1, bool))
    for r in (ours, theirs):
        warm_up(r, fleet.initial, fleet.radius, sim.camera_exposure)
    for _ in range(2):
        a = render_scene(ours, scene, fleet.radius, sim.camera_exposure)
        assert np.array_equal(a, render_scene(theirs, scene, fleet.radius, sim.camera_exposure))
    view = det.plane_camera()
    assert np.array_equal(rig.pixels.detector_view.map_to_pixel, view.map_to_pixel)
    assert rig.pixels.detector == det.detector_settings(view, float(np.median(det.body_radius(fleet))))


def live_trials(cfg: dict, tmp_path, goals: list[tuple[float, float]]) -> list[tuple[int, dict, float]]:
    """Each goal through the live stack, one after another: (the goal's stamp [ns sim], the
    planner's verdict, the true final error [m] once at rest past the plan's end)."""
    out = []
    with ready_stack(cfg, tmp_path, "closed_loop_agreement") as (stack, client):
        truth = GroundTruthLog(client.node)
        assert wait_until(truth.latest, 20), stack.log()[-2000:]
        for x, y in goals:
            gid = client.send_goal(x, y, robot="robot1")
            v = client.verdict(gid, 60)
            assert v is not None, stack.log()[-3000:]
            t_end = int(round(float(v["t_end"]) * 1e9))
            assert wait_until(lambda t_end=t_end: truth.after(t_end + int(0.5e9)), 20)
            err = float(np.hypot(*(truth.positions()[0] - np.array([x, y]))))
            sec, nsec = gid.split(".")
            out.append((int(sec) * 10**9 + int(nsec), v, err))
    return out


def runner_trials(cfg: dict, live: list[tuple[int, dict, float]], goals: list[tuple[float, float]]) -> list:
    """The same goals on the runner, each given at the live goal's stamp."""
    blocks = {k: (v or {}).get("ros__parameters", {}) for k, v in cfg.items() if k != "launch"}
    nodes = cfg["launch"]["nodes"]
    tracker = bool(nodes.get("tracker_bridge", {}).get("enabled"))
    detector = bool(nodes.get("camera_detector", {}).get("enabled"))
    loop = ClosedLoop(rig_from_blocks(blocks, tracker, detector))
    out = []
    for (stamp, _, _), goal in zip(live, goals, strict=True):
        loop.run_until(stamp)
        out.append(loop.run_goal([goal]))
    return out


@pytest.mark.slow
def test_a_seeded_trial_from_rest_agrees_to_the_stamps_nanosecond(tmp_path):
    cfg = stack_config(coil_time_constant=0.02,
                       simulator={"real_time_factor": 10.0, "coil_time_constant": 0.02, "charge_to_mass_error": 0.1,
                                  "charge_to_mass_seed": 6},  # true q/m 1.105
                       planner={"closed_loop": False, "goal_tolerance": 0.05, "p": 0})
    live = live_trials(cfg, tmp_path, GOALS)
    runner = runner_trials(cfg, live, GOALS)
    speed = 1.0 * 1.105 * 1.0    # R (q/m, the true one of seed 6) |B| [m/s]
    for (_, v, err), out in zip(live, runner, strict=True):
        assert out.verdict == v["state"], (v, out)
        commands = int(v.get("switches", "0")) + 2      # the first command, the switches, field off
        assert abs(out.final_error - err) <= commands * 2 * speed * 1e-9, (err, out.final_error, commands)
        assert abs(out.T - float(v["T"])) <= 1e-9
        print(f"{v['state']}: live {err:.12f} m, runner {out.final_error:.12f} m, {commands} commands")
    assert max(e for _, _, e in live) > 0.05  # the q/m error shows (open loop: no correction)


@pytest.mark.slow
def test_rig_trials_agree_within_the_measured_bound(tmp_path):
    """The issue-11 rig (camera, tracker bridge, closed loop): same verdicts, and final errors that
    differ by less than the goal tolerance (the differences are printed: -s)."""
    tol = 0.05
    cfg = stack_config(coil_time_constant=0.02,
                       simulator={"real_time_factor": 10.0, "coil_time_constant": 0.02, "charge_to_mass_error": 0.1,
                                  "charge_to_mass_seed": 3, "camera_rate": 30.0, "camera_latency": 0.066,
                                  "camera_position_std": 0.01, "camera_dropout": 0.05, "camera_seed": 3},
                       planner={"goal_tolerance": tol, "replan_threshold": 0.1, "max_replans": 40, "p": 0},
                       nodes={"tracker_bridge": {"module": "microdubins_ros.nodes.tracker_bridge", "enabled": True}})
    cfg["tracker_bridge"] = {"ros__parameters": {"use_sim_time": True, "detection_std": 0.01}}
    live = live_trials(cfg, tmp_path, GOALS)
    runner = runner_trials(cfg, live, GOALS)
    diffs = []
    for (_, v, err), out in zip(live, runner, strict=True):
        assert out.verdict == v["state"] == "arrived", (v, out)
        assert err <= tol and out.final_error <= tol
        diffs.append(abs(out.final_error - err))
        print(f"live {err:.6f} m ({v['replans']} replans), runner {out.final_error:.6f} m ({out.replans}): "
              f"difference {diffs[-1]:.2e} m")
    assert max(diffs) < tol and not math.isnan(max(diffs))



@pytest.mark.slow
def test_pixel_trials_agree_within_the_measured_bound(tmp_path):
    """config/camera_sim.yaml (rendered frames, the camera detector, the tracker bridge, real-time
    factor 1): same verdicts, final errors that differ by less than the goal tolerance (-s prints them)."""
    import yaml
    tol = 0.05
    cfg = yaml.safe_load(open(Path(__file__).resolve().parent.parent / "config" / "camera_sim.yaml"))
    cfg["launch"]["nodes"]["visualizer"]["enabled"] = False
    cfg["simulator"]["ros__parameters"].update({"charge_to_mass_seed": 3, "camera_seed": 3})
    goals = [(3.0, 2.0), (0.5, 4.5), (-2.0, 1.0)]
    live = live_trials(cfg, tmp_path, goals)
    runner = runner_trials(cfg, live, goals)
    diffs = []
    for (_, v, err), out in zip(live, runner, strict=True):
        assert out.verdict == v["state"] == "arrived", (v, out)
        assert err <= tol and out.final_error <= tol
        diffs.append(abs(out.final_error - err))
        print(f"pixels: live {err:.6f} m ({v['replans']} replans), runner {out.final_error:.6f} m "
              f"({out.replans}): difference {diffs[-1]:.2e} m")
    assert max(diffs) < tol and not math.isnan(max(diffs))
