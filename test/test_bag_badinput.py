"""Bad input: one line on stderr, exit status 2, no traceback."""
from __future__ import annotations

from pathlib import Path

import pytest

from helpers import microdubins, stop
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.writer import BagWriter


def assert_one_line_error(rc: int, stderr: str) -> None:
    assert rc == 2, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr


@pytest.fixture(scope="module")
def good_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("bad") / "good"
    with BagWriter(folder, chunk_size=1000) as w:
        t = w.add_topic("/x", "std_msgs/msg/String", [QosProfile()])
        for i in range(100):
            w.write(t, b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00", 10**9 + i * 10**6, 10**9)
    return folder


@pytest.fixture(scope="module")
def truncated_bag(good_bag: Path) -> Path:
    folder = good_bag.parent / "truncated"
    folder.mkdir()
    data = (good_bag / "good_0.mcap").read_bytes()
    (folder / "truncated_0.mcap").write_bytes(data[: len(data) * 2 // 3])
    return folder


@pytest.mark.ros
def test_record_existing_bag(tmp_path: Path) -> None:
    (tmp_path / "there").mkdir()
    r = microdubins("record", "-a", "-o", str(tmp_path / "there"))
    assert_one_line_error(r.returncode, r.stderr)
    assert "already exists" in r.stderr


@pytest.mark.ros
def test_record_unwritable_folder(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("not a folder")
    r = microdubins("record", "-a", "-o", str(tmp_path / "file" / "bag"))
    assert_one_line_error(r.returncode, r.stderr)
    assert "not writable" in r.stderr


@pytest.mark.ros
def test_recorder_node_refuses_existing_bag(tmp_path: Path, procs) -> None:
    (tmp_path / "there").mkdir()
    proc = procs.recorder("-p", f"output:={tmp_path / 'there'}", "-p", "all:=true")
    rc, _, err = stop(proc, sig=0, timeout=20)
    assert_one_line_error(rc, err)


@pytest.mark.ros
@pytest.mark.parametrize("command", [["bag", "info"], ["replay"], ["plot", "-o", "/tmp/x.png"]])
def test_nonexistent_bag(tmp_path: Path, command: list[str]) -> None:
    r = microdubins(*command[:1], *([command[1]] if command[0] == "bag" else []),
            str(tmp_path / "missing"), *command[1:] if command[0] == "plot" else [])
    assert_one_line_error(r.returncode, r.stderr)
    assert "no such bag" in r.stderr


@pytest.mark.ros
@pytest.mark.parametrize("command", ["info", "replay", "plot"])
def test_truncated_bag(truncated_bag: Path, tmp_path: Path, command: str) -> None:
    args = {"info": ["bag", "info", str(truncated_bag)],
            "replay": ["replay", str(truncated_bag)],
            "plot": ["plot", str(truncated_bag), "-o", str(tmp_path / "p.png")]}[command]
    r = microdubins(*args)
    assert_one_line_error(r.returncode, r.stderr)
    assert "truncated" in r.stderr
    bare = microdubins(*[a if a != str(truncated_bag) else str(truncated_bag / "truncated_0.mcap")
                 for a in args])
    assert_one_line_error(bare.returncode, bare.stderr)


def test_info_good_bag(good_bag: Path) -> None:
    r = microdubins("bag", "info", str(good_bag))
    assert r.returncode == 0, r.stderr
    assert "Messages:          100" in r.stdout
    assert "Topic: /x | Type: std_msgs/msg/String | Count: 100 | Serialization Format: cdr" \
        in r.stdout
