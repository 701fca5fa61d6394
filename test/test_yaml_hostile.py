"""Hostile YAML files (issue 23, items 6 and 7): every YAML file the stack reads goes through
``core.yaml_file.read_yaml``, which refuses aliases (a "billion laughs" bomb), nesting deeper
than ``MAX_DEPTH``, files above ``MAX_BYTES`` and a parse that outlasts its deadline, each with
one line.  ``microdubins fleet`` also refuses more than ``MAX_ROBOTS`` robots, and its
``--time-limit`` covers reading the file.  ROS-free.
"""
from __future__ import annotations

import time
from pathlib import Path

import pytest
import yaml

from helpers import ROOT, microdubins_here
from microdubins_ros.commands.fleet import MAX_ROBOTS, load_problem
from microdubins_ros.core.yaml_file import MAX_BYTES, MAX_DEPTH, load_yaml_text, read_yaml


def bomb(levels: int = 8) -> str:
    """A problem file of a few hundred bytes whose field_magnitude is 9**levels floats once walked
    (the old loader took 10.8 s and 860 MB to print its error for 8 levels, 485 bytes)."""
    parts = ["&a0 [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]"]
    parts += [f"&a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, levels)]
    return "field_magnitude: [" + ", ".join(parts) + "]\nrobots: [{x: 0.0, y: 0.0, alpha: 0.0, target: [1.0, 1.0]}]\n"


def problem_text(n: int) -> str:
    """A fleet problem of ``n`` robots on a 3 m grid, each with its own target."""
    rows = [f"  - {{name: r{k}, x: {(k % 100) * 3.0}, y: {(k // 100) * 3.0}, alpha: 0.25, radius: 1.0, "
            f"charge_to_mass: {1.0 + (k % 7) * 0.1:.1f}, target: [{(k % 100) * 3.0 + 1.25}, {(k // 100) * 3.0 + 1.5}]}}"
            for k in range(n)]
    return "field_magnitude: 1.0\nrobots:\n" + "\n".join(rows) + "\n"


def refused(path: Path, *extra: str) -> str:
    """The one stderr line of ``microdubins fleet PATH`` exiting 2."""
    out = microdubins_here("fleet", str(path), *extra)
    lines = out.stderr.splitlines()
    assert out.returncode == 2 and len(lines) == 1, (out.returncode, out.stderr[:2000])
    assert "Traceback" not in out.stderr
    return lines[0]


def test_an_alias_bomb_is_refused_at_the_first_alias(tmp_path):
    path = tmp_path / "bomb.yaml"
    path.write_text(bomb())
    assert path.stat().st_size < 500
    t0 = time.monotonic()
    line = refused(path)
    assert "YAML aliases (*name) are not allowed (line 1, column" in line, line
    assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize("text", ["a: &x [1.0]\nb: *x\n", "base: &b {x: 1}\nrobot:\n  <<: *b\n  y: 2\n"])
def test_aliases_and_merge_keys_are_refused(text):
    with pytest.raises(ValueError, match="aliases"):
        load_yaml_text(text)


def test_an_anchor_alone_and_plain_documents_load_as_safe_load_does():
    assert load_yaml_text("a: &x [1.0, 2.0]\n") == {"a": [1.0, 2.0]}
    for path in sorted((ROOT / "config").glob("*.yaml")):
        assert read_yaml(path, "config") == yaml.safe_load(path.read_text()), path
    assert load_yaml_text("") is None


def test_nesting_deeper_than_the_limit_is_refused():
    assert load_yaml_text("[" * MAX_DEPTH + "]" * MAX_DEPTH) is not None
    with pytest.raises(ValueError, match=f"nested deeper than {MAX_DEPTH} levels"):
        load_yaml_text("[" * (MAX_DEPTH + 1) + "]" * (MAX_DEPTH + 1))
    block = "a:\n" + "".join("  " * k + "- \n" for k in range(1, MAX_DEPTH + 5))
    with pytest.raises(ValueError, match="nested deeper"):
        load_yaml_text(block)


def test_a_file_above_the_size_limit_is_refused_without_reading_it_all(tmp_path):
    path = tmp_path / "big.yaml"
    path.write_text("# " + "x" * MAX_BYTES + "\n")
    assert "is larger than 1048576 bytes: refused" in refused(path)
    with pytest.raises(ValueError, match="larger than"):
        read_yaml("/dev/zero", "problem file")  # endless: only MAX_BYTES + 1 bytes are read


def test_not_utf8_is_one_line(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes(b"robots: [\xff]\n")
    assert "not UTF-8 text" in refused(path)


def test_a_thousand_robot_problem_fits_the_size_limit_with_room(tmp_path):
    """The largest honest problem: 1,000 robots are about 105 kB, a tenth of MAX_BYTES."""
    path = tmp_path / "p1000.yaml"
    path.write_text(problem_text(MAX_ROBOTS))
    assert path.stat().st_size < MAX_BYTES / 8
    problem, names = load_problem(str(path))
    assert len(names) == MAX_ROBOTS and problem.starts.shape == (MAX_ROBOTS, 3)
    path.write_text(problem_text(MAX_ROBOTS + 1))
    assert f"{MAX_ROBOTS + 1} robots, at most {MAX_ROBOTS}" in refused(path)


def test_the_time_limit_covers_reading_the_file(tmp_path):
    """A file just under MAX_BYTES that is all small scalars takes seconds to parse (3.4 s at load 1.7,
    4.9-8.6 s at load 10 here); with --time-limit 1 the run ends about 1 s after it started."""
    path = tmp_path / "slow.yaml"
    path.write_text("robots: [" + "0," * (MAX_BYTES // 2 - 8) + "0]\n")
    assert path.stat().st_size <= MAX_BYTES
    t0 = time.monotonic()
    line = refused(path, "--time-limit", "1")
    elapsed = time.monotonic() - t0
    assert "not read within the time limit" in line, line
    assert elapsed < 1.0 + 1.0, elapsed  # the limit, and a second for a loaded machine


def test_the_deadline_is_checked_while_composing():
    text = "robots: [" + "0," * 100000 + "0]\n"
    with pytest.raises(ValueError, match="not read within the time limit"):
        load_yaml_text(text, deadline=time.monotonic())
    assert len(load_yaml_text(text, deadline=time.monotonic() + 60.0)["robots"]) == 100001
