"""Campaigns without ROS: the closed-loop runner, campaign files, `microdubins trials` (issue 21).

The live-stack agreement and the parameter tables against the nodes: test_closed_loop_ros.py;
the Dask cluster: test_campaign_dask.py.
"""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import textwrap
from pathlib import Path

import pytest

from helpers import PYTHON, Processes, microdubins_here, stop, wait_until
from microdubins_ros.commands.trials import load_campaign
from microdubins_ros.core.campaign import WALL_COLUMNS, CampaignError, apply_point, run_trial

#: Fast trials: the bundled robot, coil lag and q/m error, exact poses (no camera), no min_dwell.
FAST = """\
name: fast
base: default
set:
  simulator: {coil_time_constant: 0.02, charge_to_mass_error: 0.1, real_time_factor: 10.0, publish_rate: 100.0}
  planner: {coil_time_constant: 0.02, goal_tolerance: 0.05, replan_threshold: 0.05, max_replans: 5, p: 0,
            command_lead_time: 1.0}
trials: %d
seeds: [1]
goals: {random: {min: 2, max: 6}}
sweep:
  charge_to_mass_error: [0.0, 0.05]
"""

#: The issue-11 rig: camera (noise, latency, dropout), tracker bridge, lag, q/m error.
RIG = """\
name: rig
base: default
set:
  simulator: {real_time_factor: 10.0, publish_rate: 100.0, coil_time_constant: 0.02, charge_to_mass_error: 0.1,
              camera_rate: 30.0, camera_latency: 0.066, camera_position_std: 0.01, camera_dropout: 0.05}
  planner: {goal_tolerance: 0.05, replan_threshold: 0.1, max_replans: 40, p: 0, command_lead_time: 1.0,
            coil_time_constant: 0.02}
  tracker_bridge: {detection_std: 0.01, coil_time_constant: 0.02}
trials: 2
seeds: [3]
warmup_goals: 1
"""


def write(tmp: Path, text: str, name: str = "c.yaml") -> Path:
    path = tmp / name
    path.write_text(textwrap.dedent(text))
    return path


def table(folder: Path) -> list[dict[str, str]]:
    """results.csv without the wall-time columns (machine-dependent)."""
    with open(folder / "results.csv") as f:
        return [{k: v for k, v in row.items() if k not in WALL_COLUMNS} for row in csv.DictReader(f)]


def same_row(a: dict, b: dict) -> bool:
    def strip(r: dict) -> dict:
        return {k: v for k, v in r.items() if k not in WALL_COLUMNS}
    return strip(a) == strip(b)


def test_a_rig_trial_is_reproducible_and_its_seeds_matter(tmp_path):
    camp = load_campaign(str(write(tmp_path, RIG)))
    a, b = run_trial(camp.specs[0]), run_trial(camp.specs[0])
    assert same_row(a, b)
    assert a["verdict"] == "arrived" and a["final_error_R"] <= 0.05, a
    other = run_trial(camp.specs[1])  # another trial: other goal, other camera noise, other q/m error
    assert other["goal_x"] != a["goal_x"] and other["final_error_m"] != a["final_error_m"]
    assert a["sim_s"] / a["wall_s"] > 2.0  # far faster than real time (the target is measured in benchmarks.md)


def test_sweep_keys_reach_their_nodes():
    blocks = apply_point({"simulator": {"publish_rate": 50.0}}, {"coil_time_constant": 0.05,
                                                                 "simulator.camera_latency": 0.1})
    assert blocks["simulator"] == {"publish_rate": 50.0, "coil_time_constant": 0.05, "camera_latency": 0.1}
    assert blocks["planner"] == {"coil_time_constant": 0.05}
    assert blocks["tracker_bridge"] == {"coil_time_constant": 0.05}


def test_a_grid_and_a_list(tmp_path):
    grid = load_campaign(str(write(tmp_path, FAST % 2 + "  coil_time_constant: [0.0, 0.01, 0.02]\n")))
    assert len(grid.points) == 6 and len(grid.specs) == 12 and grid.swept == ["charge_to_mass_error",
                                                                             "coil_time_constant"]
    listed = load_campaign(str(write(tmp_path, (FAST % 3).split("sweep:")[0] + textwrap.dedent("""\
        sweep:
          list:
            - {camera_latency: 0.0}
            - {charge_to_mass_error: 0.1, planner.min_dwell: 0.1}
        """))))
    assert listed.points == [{"camera_latency": 0.0}, {"charge_to_mass_error": 0.1, "planner.min_dwell": 0.1}]
    assert listed.specs[3].blocks["planner"]["min_dwell"] == 0.1


BAD = [
    ("sweep:\n  charge_to_mass_error: [0.0, 0.05]", "sweep:\n  camera_lag: [0.1]", "unknown parameter 'camera_lag'"),
    ("sweep:\n  charge_to_mass_error: [0.0, 0.05]", "sweep:\n  camera_dropout: [0.0, 2.0]",
     "simulator.camera_dropout = 2.0 is out of range [0, 1]"),
    ("sweep:\n  charge_to_mass_error: [0.0, 0.05]", "sweep:\n  camera_latency: 0.1", "must be a list"),
    ("base: default", "base: no_such_config", "base: cannot read config 'no_such_config'"),
    ("trials: 4", "trials: 0", "trials must be a whole number in [1"),
    ("goals: {random: {min: 2, max: 6}}", "goals: {random: {min: 2, max: 1}}", "goals.random.max"),
    ("goals: {random: {min: 2, max: 6}}", "goals: {fixed: [[1, nan]]}", "goals.fixed"),
    ("name: fast", "nmae: fast", "unknown key(s) ['nmae']"),
    ("simulator: {coil", "simulator: {camera_rate: 30.0, coil", "tracker bridge is not enabled"),
]


@pytest.mark.parametrize("old,new,message", BAD, ids=[b[2][:24] for b in BAD])
def test_a_bad_campaign_is_one_line_exit_2(tmp_path, old, new, message):
    text = FAST % 4
    assert old in text
    path = write(tmp_path, text.replace(old, new))
    with pytest.raises(CampaignError):
        load_campaign(str(path))
    r = microdubins_here("trials", str(path), "-o", str(tmp_path / "out"))
    assert r.returncode == 2, r
    assert message in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr


def test_results_folder_problems_are_one_line_exit_2(tmp_path):
    camp = write(tmp_path, FAST % 1)
    (tmp_path / "file").write_text("x")
    r = microdubins_here("trials", str(camp), "-o", str(tmp_path / "file" / "sub"))
    assert r.returncode == 2 and "cannot be written" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    r = microdubins_here("trials", str(camp), "-o", str(tmp_path / "o"), "--workers", "1", "--json")
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["finished"] == 2 and [s["trials"] for s in summary["summary"]] == [1, 1]
    r = microdubins_here("trials", str(camp), "-o", str(tmp_path / "o"), "--workers", "1")
    assert r.returncode == 2 and "--resume" in r.stderr and r.stderr.count("\n") == 1, r.stderr
    changed = write(tmp_path, (FAST % 1).replace("[0.0, 0.05]", "[0.0, 0.06]"))
    r = microdubins_here("trials", str(changed), "-o", str(tmp_path / "o"), "--resume")
    assert r.returncode == 2 and "another campaign" in r.stderr, r.stderr
    r = microdubins_here("trials", str(camp), "-o", str(tmp_path / "w"), "--workers", "0")
    assert r.returncode == 2 and "--workers" in r.stderr


def test_without_the_campaign_extra_one_line(tmp_path, monkeypatch):
    import importlib.util
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pyarrow" else real(name, *a))
    r = microdubins_here("trials", str(write(tmp_path, FAST % 1)))
    assert r.returncode == 2 and "microdubins_ros[campaign]" in r.stderr and r.stderr.count("\n") == 1, r.stderr


@pytest.mark.slow
def test_killed_halfway_then_resumed_gives_the_straight_table(tmp_path):
    camp = write(tmp_path, FAST % 6)  # 12 trials
    straight = microdubins_here("trials", str(camp), "-o", str(tmp_path / "straight"), "--workers", "1")
    assert straight.returncode == 0, straight.stderr
    journal = tmp_path / "killed" / "rows.jsonl"
    with Processes() as procs:
        p = procs.start([PYTHON, "-m", "microdubins_ros.cli", "trials", str(camp), "-o", str(tmp_path / "killed"),
                         "--workers", "1"])
        assert wait_until(lambda: journal.is_file() and journal.read_text().count("\n") >= 4, 60)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    kept = journal.read_text().count("\n")
    assert 4 <= kept < 12
    resumed = microdubins_here("trials", str(camp), "-o", str(tmp_path / "killed"), "--resume", "--workers", "1")
    assert resumed.returncode == 0, resumed.stderr
    assert table(tmp_path / "killed") == table(tmp_path / "straight")
    assert len(table(tmp_path / "killed")) == 12
    # Ctrl-C: the finished rows are written out, exit 130, --resume finishes the rest
    with Processes() as procs:
        p = procs.start([PYTHON, "-m", "microdubins_ros.cli", "trials", str(camp), "-o", str(tmp_path / "c"),
                         "--workers", "2"])
        journal = tmp_path / "c" / "rows.jsonl"
        assert wait_until(lambda: journal.is_file() and journal.read_text().count("\n") >= 2, 60)
        code, _, err = stop(p, signal.SIGINT, 30)
    assert code == 130 and "interrupted" in err and "Traceback" not in err, err
    written = table(tmp_path / "c")
    assert 2 <= len(written) < 12 and all(row in table(tmp_path / "straight") for row in written)
    again = microdubins_here("trials", str(camp), "-o", str(tmp_path / "c"), "--resume", "--workers", "2", "--plot")
    assert again.returncode == 0, again.stderr
    assert table(tmp_path / "c") == table(tmp_path / "straight")
    assert (tmp_path / "c" / "plot_charge_to_mass_error.png").stat().st_size > 1000
    assert (tmp_path / "c" / "results.parquet").is_file()


def test_bundled_campaigns_load_by_name_from_anywhere(tmp_path, monkeypatch):
    """Each config/campaign_*.yaml is shipped (package data) and named as a launch config is:
    ``microdubins trials campaign_rig`` from any folder; a name that is neither exits 2."""
    root = Path(__file__).resolve().parent.parent
    shipped = root / "microdubins_ros" / "config"
    monkeypatch.chdir(tmp_path)
    for path in sorted((root / "config").glob("campaign_*.yaml")):
        assert (shipped / path.name).resolve() == path.resolve(), f"{path.name} is not package data"
        camp = load_campaign(path.stem)
        assert camp.specs and camp.name == path.stem, path
    r = microdubins_here("trials", "no_such_campaign", "-o", str(tmp_path / "x"))
    assert r.returncode == 2 and "cannot read campaign" in r.stderr and "Traceback" not in r.stderr, r


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() != 0, reason="mounts a tmpfs (root)")
def test_a_full_disk_is_one_line_exit_2_and_the_journal_stays_readable(tmp_path):
    """A results folder on an 8 KiB tmpfs fills up mid-campaign: one line naming the folder's
    file and the cause, exit 2, no traceback; what was written of the journal still reads
    (``--resume`` elsewhere can use it)."""
    camp = write(tmp_path, FAST % 40)
    disk = tmp_path / "disk"
    disk.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8k", "tmpfs", str(disk)], check=True, timeout=30)
    try:
        r = microdubins_here("trials", str(camp), "-o", str(disk / "out"), "--workers", "1")
        assert r.returncode == 2, (r.returncode, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and "No space left on device" in lines[0] and "Traceback" not in r.stderr, r.stderr
        journal = disk / "out" / "rows.jsonl"
        if journal.is_file():
            for line in journal.read_text().splitlines()[:-1]:   # (the last one may be cut short)
                assert json.loads(line)["verdict"]
    finally:
        subprocess.run(["umount", str(disk)], check=False, timeout=30)
