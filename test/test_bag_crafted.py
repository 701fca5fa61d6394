"""Crafted bags (issue 23, item 9): a bag's type names import only installed ROS interface
packages (never the module ``this``, never a package in the working directory), and every file
a bag's metadata names lies inside its folder (no absolute path, no ``..``, no symlink out).

Each bag is written in a tmp folder here; ``bag info`` and ``reindex`` run in this process (no
ROS), the replay as a child process whose working directory holds the hostile package."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from helpers import PYTHON, microdubins_here, ros_env
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.nodes.messages import message_class

ZEN = "Beautiful is better than ugly"
#: A String message "a" in CDR.
STRING_A = b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00"


def hostile_package(folder: Path) -> Path:
    """An ``evilpkg`` package in ``folder`` that looks like a rosidl one (a ``msg`` submodule, a
    type support file) and writes a marker file when imported; the marker's path."""
    marker = folder / "MARKER"
    package = folder / "evilpkg"
    (package / "msg").mkdir(parents=True)
    (package / "__init__.py").write_text(f"open({str(marker)!r}, 'w').write('imported')\n")
    (package / "msg" / "__init__.py").write_text("class X:\n    pass\n")
    (package / "evilpkg_s__rosidl_typesupport_c.so").write_bytes(b"")
    return marker


def crafted_bag(folder: Path) -> Path:
    """A bag with a ``this/msg/Zen`` topic, an ``evilpkg/msg/X`` topic and a good /chatter."""
    bag = folder / "crafted"
    with BagWriter(bag) as writer:
        for k, (topic, type_name) in enumerate([("/zen", "this/msg/Zen"), ("/evil", "evilpkg/msg/X"),
                                                ("/chatter", "std_msgs/msg/String")]):
            topic_id = writer.add_topic(topic, type_name, [QosProfile()])
            writer.write(topic_id, STRING_A, 10**18 + k, 10**18)
    return bag


# -- type names -------------------------------------------------------------------------------
def test_the_module_this_is_not_imported(capsys: pytest.CaptureFixture[str]) -> None:
    had_this = "this" in sys.modules
    with pytest.raises(ImportError, match="not a ROS interface package"):
        message_class("this/msg/Zen")
    assert ZEN not in capsys.readouterr().out
    assert had_this or "this" not in sys.modules


def test_a_package_in_the_working_directory_is_not_imported(tmp_path: Path,
                                                            monkeypatch: pytest.MonkeyPatch) -> None:
    marker = hostile_package(tmp_path)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", ["", str(tmp_path), *sys.path])   # as python -m puts it
    with pytest.raises(ImportError, match="evilpkg/msg/X is not installed"):
        message_class("evilpkg/msg/X")
    assert not marker.exists() and "evilpkg" not in sys.modules


def test_installed_interface_types_still_resolve() -> None:
    assert message_class("std_msgs/msg/String").__name__ == "String"
    assert message_class("std_srvs/srv/Trigger_Event").__name__ == "Trigger_Event"
    assert message_class("geometry_msgs/PoseArray").__name__ == "PoseArray"
    for bad in ("os/msg/X", "json/msg/X", "nosuch_pkg/msg/X"):
        with pytest.raises(ImportError, match="not a ROS interface package"):
            message_class(bad)


@pytest.mark.ros
@pytest.mark.slow
def test_replay_of_a_crafted_bag_imports_nothing_from_the_working_directory(tmp_path: Path) -> None:
    bag = crafted_bag(tmp_path)
    marker = hostile_package(tmp_path)
    out = subprocess.run([PYTHON, "-m", "microdubins_ros.cli", "replay", str(bag),
                          "--discovery-wait", "0.5"], cwd=tmp_path, env=ros_env(),
                         capture_output=True, text=True, timeout=120)
    print(out.stdout, out.stderr)
    assert out.returncode == 0, out.stderr
    assert ZEN not in out.stdout + out.stderr and not marker.exists()
    assert "Traceback" not in out.stderr
    skipped = [line for line in out.stderr.splitlines() if line.startswith("replay: skipping")]
    assert len(skipped) == 2 and "/zen" in skipped[0] + skipped[1] and "/evil" in skipped[0] + skipped[1]
    assert "published 1 messages on 1 topics" in out.stderr


# -- files a bag names ------------------------------------------------------------------------
def rewrite_metadata(bag: Path, key: str, name: str) -> None:
    """Put ``name`` into ``key`` (``relative_file_paths`` or ``files``) of the bag's metadata."""
    path = bag / "metadata.yaml"
    data = yaml.safe_load(path.read_text())
    info = data["rosbag2_bagfile_information"]
    if key == "files":
        info["files"][0]["path"] = name
    else:
        info["relative_file_paths"] = [name]
    path.write_text(yaml.safe_dump(data))


def good_bag(folder: Path) -> Path:
    bag = folder / "bag"
    with BagWriter(bag) as writer:
        topic = writer.add_topic("/x", "std_msgs/msg/String", [QosProfile()])
        writer.write(topic, STRING_A, 10**18, 10**18)
    return bag


def one_line_refusal(*args: str) -> str:
    """Run ``microdubins ARGS`` here; assert exit 2 with one line and no traceback; the line."""
    result = microdubins_here(*args)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2 and len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr and "root:" not in result.stdout
    return lines[0]


@pytest.mark.parametrize("key", ["relative_file_paths", "files"])
@pytest.mark.parametrize("name", ["../../../../../../etc/passwd", "/etc/passwd", "sub/../../x.mcap"])
def test_metadata_naming_a_file_outside_the_bag_is_refused(tmp_path: Path, key: str, name: str) -> None:
    bag = good_bag(tmp_path)
    rewrite_metadata(bag, key, name)
    line = one_line_refusal("bag", "info", str(bag))
    assert "outside the bag folder" in line and name in line, line


def test_a_symlink_out_of_the_bag_is_refused(tmp_path: Path) -> None:
    bag = good_bag(tmp_path)
    (bag / "link.mcap").symlink_to("/etc/passwd")
    rewrite_metadata(bag, "files", "link.mcap")
    assert "outside the bag folder" in one_line_refusal("bag", "info", str(bag))
    (bag / "metadata.yaml").unlink()           # no metadata: the folder's *.mcap files
    assert "outside the bag folder" in one_line_refusal("bag", "info", str(bag))
    passwd = Path("/etc/passwd").read_bytes()
    assert "outside the bag folder" in one_line_refusal("bag", "reindex", str(bag))
    assert Path("/etc/passwd").read_bytes() == passwd


def test_a_symlink_inside_the_bag_is_still_read(tmp_path: Path) -> None:
    bag = good_bag(tmp_path)
    (bag / "bag_0.mcap").rename(bag / "real.mcap")
    (bag / "bag_0.mcap").symlink_to("real.mcap")
    result = microdubins_here("bag", "info", str(bag))
    assert result.returncode == 0, result.stderr
    assert "Topic: /x | Type: std_msgs/msg/String | Count: 1" in result.stdout


BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True))


def test_an_alias_bomb_in_metadata_is_refused_at_once(tmp_path: Path) -> None:
    """A metadata.yaml that is a "billion laughs" (9^9 strings once walked): one line, no memory blow-up."""
    bag = good_bag(tmp_path)
    path = bag / "metadata.yaml"
    text = path.read_text().replace("relative_file_paths:", "relative_file_paths: *i\n  old_paths:", 1)
    path.write_text(BOMB + text)
    line = one_line_refusal("bag", "info", str(bag))
    assert "metadata" in line and "malformed" in line, line
