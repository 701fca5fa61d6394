"""`microdubins demo`: the README's main job, as a user runs it (its own stack, own processes)."""
import json
import subprocess
import sys

from stack_helpers import ROOT, stack_env


def microdubins(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "microdubins_ros.cli", *args], capture_output=True,
                          text=True, env=stack_env(), cwd=ROOT, timeout=timeout)


def test_demo_json_runs_the_papers_example():
    r = microdubins("demo", "--json", "--quiet", timeout=90)
    assert r.returncode == 0, r
    summary = json.loads(r.stdout)
    assert summary["goal"] == [4.0, 4.0] and summary["state"] == "arrived"
    assert abs(summary["T"] - 7.78) < 0.005 and summary["final_error"] < 1e-6
    assert summary["wall_time"] < 30.0


def test_demo_with_another_config(tmp_path):
    import yaml
    from stack_helpers import stack_config
    cfg = stack_config()
    cfg["launch"]["demo"] = {"goal": [-2.0, 3.0], "timeout": 60.0}
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump(cfg))
    r = microdubins("demo", "--config", str(path), timeout=90)
    assert r.returncode == 0, r
    assert "state arrived" in r.stdout and "goal (-2, 3)" in r.stdout
