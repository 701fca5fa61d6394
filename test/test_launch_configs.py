"""Bundled configs by name (``microdubins launch NAME``, ``microdubins configs``) and ``launch``
without the ROS wheels: one line, exit 2, no traceback (issue 22 item 7). ROS-free."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from helpers import ROOT, microdubins_here
from microdubins_ros.launch import ConfigError, bundled_config, bundled_configs, load_config, resolve_config


def test_configs_lists_every_bundled_launch_config() -> None:
    result = microdubins_here("configs")
    assert result.returncode == 0, result.stderr
    names = [line.split()[0] for line in result.stdout.splitlines()]
    assert names == sorted(bundled_configs())
    assert {"default.yaml", "fleet3.yaml", "rig.yaml"} <= set(names)
    assert "fleet_problem.yaml" not in names        # a fleet problem, not a launch config
    paths = microdubins_here("configs", "--paths").stdout.splitlines()
    assert all(Path(line.split()[1]).is_file() for line in paths)


def test_a_bundled_config_is_found_by_name_from_any_folder(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    for name in ("fleet3.yaml", "fleet3"):
        assert resolve_config(name) == bundled_config("fleet3.yaml")
        assert load_config(name).node_params("simulator")
    (tmp_path / "fleet3.yaml").write_text((ROOT / "config" / "default.yaml").read_text())
    assert resolve_config("fleet3.yaml") == Path("fleet3.yaml")   # a file here wins over the name
    with pytest.raises(ConfigError, match="no bundled config of that name.*fleet3.yaml"):
        resolve_config("nosuch")
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config("sub/nosuch.yaml")        # a path is never looked up by name


def test_launch_without_rclpy_says_so_in_one_line(tmp_path: Path) -> None:
    shim = tmp_path / "rclpy"
    shim.mkdir()
    (shim / "__init__.py").write_text('raise ImportError("No module named \'rclpy\'")\n')
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}")
    result = subprocess.run([sys.executable, "-m", "microdubins_ros.cli", "launch", "fleet3"],
                            cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert "rclpy" in lines[0] and "microdubins_ros[ros]" in lines[0]
