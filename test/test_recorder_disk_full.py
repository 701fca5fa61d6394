"""A full disk (a 2 MiB tmpfs): the recorder, ``bag reindex`` and ``record`` each say so in one
line, exit non-zero, leave no traceback and no half-written file behind; every complete chunk
survives.

Mounting needs root (CI runs as root); elsewhere the tests skip with that reason.
"""
from __future__ import annotations

import gc
import os
import re
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.records import Message
from mcap.stream_reader import StreamReader

from helpers import PYTHON, ROOT, microdubins, ros_env
from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.writer import BagWriter

TOPIC = "/disk_filler"
PAYLOAD = 10_000        # bytes per message
PERIOD = 0.005          # s between messages: 2 MB/s fills 2 MiB in about a second


@pytest.fixture
def disk() -> Iterator[Path]:
    """A fresh 2 MiB tmpfs, unmounted at the end even when the test fails."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root (CI runs as root)")
    point = Path(tempfile.mkdtemp(prefix="diskfull-"))
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(point)],
                   check=True, timeout=10)
    try:
        yield point
    finally:
        gc.collect()    # files a failed test left open keep the mount busy
        if subprocess.run(["umount", str(point)], timeout=10).returncode != 0:
            subprocess.run(["umount", "-l", str(point)], check=True, timeout=10)
        point.rmdir()


def fill(disk: Path) -> Path:
    """Write a filler file until the disk reports ENOSPC; returns it."""
    filler = disk / "filler"
    with open(filler, "wb", buffering=0) as f:
        try:
            while True:
                f.write(b"\0" * 4096)
        except OSError:
            pass
    return filler


def grow(disk: Path) -> None:
    """Free space the way an operator would: the tmpfs grows to 16 MiB, files kept."""
    subprocess.run(["mount", "-o", "remount,size=16m", str(disk)], check=True, timeout=10)


def listing(folder: Path) -> dict[str, bytes]:
    """Every file below ``folder`` with its content (to show what a failed command left)."""
    return {str(p.relative_to(folder)): p.read_bytes() if p.is_file() else b"<dir>"
            for p in sorted(folder.rglob("*"))}


def error_lines(text: str) -> list[str]:
    """The ERROR/FATAL log lines and ``error:`` lines of a command's output."""
    return [line for line in text.splitlines()
            if "[ERROR]" in line or "[FATAL]" in line or ": error:" in line]


def complete_chunk_messages(path: Path) -> int:
    """Messages of a (possibly cut) MCAP file that a stream reader gets out of whole chunks."""
    count = 0
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f).records:
                count += isinstance(record, Message)
        except Exception:  # noqa: BLE001 - the cut tail ends the count
            pass
    return count


def publish_until_exit(rec: subprocess.Popen[bytes], seconds: float) -> float:
    """Publish 10 kB messages on TOPIC from a private rclpy context until ``rec`` exits.

    Returns the seconds from the first message to the recorder's exit (``seconds`` at most)."""
    import rclpy
    from std_msgs.msg import UInt8MultiArray
    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node("disk_filler", context=context)
        pub = node.create_publisher(UInt8MultiArray, TOPIC, 10)
        deadline = time.monotonic() + 20
        while pub.get_subscription_count() == 0 and rec.poll() is None:
            assert time.monotonic() < deadline, "the recorder never subscribed"
            time.sleep(0.02)
        msg = UInt8MultiArray(data=bytes(PAYLOAD))
        start = time.monotonic()
        while rec.poll() is None and time.monotonic() - start < seconds:
            pub.publish(msg)
            time.sleep(PERIOD)
        return time.monotonic() - start
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.ros
def test_recorder_stops_on_full_disk(disk: Path, tmp_path: Path) -> None:
    bag = disk / "bag"
    log = tmp_path / "recorder.log"
    with open(log, "wb") as out:
        rec = subprocess.Popen(
            [PYTHON, "-m", "microdubins_ros.nodes.recorder", "--ros-args",
             "-p", f"output:={bag}", "-p", f"topics:=[{TOPIC}]", "-p", "chunk_max_age:=0.2",
             "-p", "topic_polling_interval:=0.05"], cwd=ROOT, env=ros_env(), stdout=out,
            stderr=out)
        try:
            took = publish_until_exit(rec, seconds=15)
            rc = rec.wait(timeout=10)
        finally:
            if rec.poll() is None:
                rec.kill()
                rec.wait()
    text = log.read_text()
    print(text)
    assert "Traceback" not in text
    assert rc > 0 and took < 10, f"status {rc} after {took:.1f} s"
    errors = error_lines(text)
    assert len(errors) == 1 and "disk" in errors[0], errors
    files = sorted(bag.glob("*.mcap"))
    assert files and not list(disk.rglob("*.tmp"))
    kept = sum(complete_chunk_messages(f) for f in files)
    assert kept > 0
    if "reindex" not in errors[0]:   # the bag was finished: readable as it is
        assert microdubins("bag", "info", str(bag)).returncode == 0

    grow(disk)
    result = microdubins("bag", "reindex", str(bag))
    assert result.returncode == 0, result.stderr
    with BagReader(bag) as reader:
        assert reader.message_count == len(list(reader.messages())) >= kept
        said = re.search(r"after (\d+) messages", errors[0])
        assert said is None or int(said.group(1)) == reader.message_count, errors[0]
    assert microdubins("bag", "info", str(bag)).returncode == 0


def test_bag_left_for_reindex_when_even_the_summary_does_not_fit(disk: Path) -> None:
    bag = disk / "bag"
    writer = BagWriter(bag, chunk_size=50_000).open()
    topic = writer.add_topic("/x", "std_msgs/msg/UInt8MultiArray", [QosProfile()])
    with pytest.raises(BagError, match="disk full after") as stopped:
        for i in range(1000):
            writer.write(topic, bytes(PAYLOAD), 10**9 + i * 10**6, 10**9)
    fill(disk)      # takes the space the cut-off chunk freed: the summary cannot be written
    with pytest.raises(BagError, match="bag reindex") as closed:
        writer.close()
    print(closed.value)
    assert str(closed.value).startswith(str(stopped.value)) and "\n" not in str(closed.value)
    assert sorted(p.name for p in bag.iterdir()) == ["bag_0.mcap"]
    kept = int(re.search(r"after (\d+) messages", str(stopped.value)).group(1))
    assert complete_chunk_messages(bag / "bag_0.mcap") == kept > 0

    grow(disk)      # reindex rewrites the file beside itself: it needs that much space
    assert microdubins("bag", "reindex", str(bag)).returncode == 0
    with BagReader(bag) as reader:
        assert reader.message_count == len(list(reader.messages())) == kept


@pytest.fixture
def cut_bag(tmp_path: Path) -> Path:
    """A finished bag of several chunks on the normal disk (cut or moved by the tests)."""
    folder = tmp_path / "src"
    with BagWriter(folder, chunk_size=20_000) as w:
        topic = w.add_topic("/x", "std_msgs/msg/UInt8MultiArray", [QosProfile()])
        for i in range(40):
            w.write(topic, bytes(4000), 10**9 + i * 10**6, 10**9)
    return folder


@pytest.mark.parametrize("damage", ["cut file", "no metadata.yaml"])
def test_reindex_on_full_disk(disk: Path, cut_bag: Path, damage: str) -> None:
    bag = disk / "bag"
    bag.mkdir()
    data = (cut_bag / "src_0.mcap").read_bytes()
    (bag / "bag_0.mcap").write_bytes(data[: len(data) * 2 // 3] if damage == "cut file" else data)
    kept = complete_chunk_messages(bag / "bag_0.mcap")
    fill(disk)
    before = listing(disk)
    result = microdubins("bag", "reindex", str(bag))
    print(result.stdout, result.stderr)
    assert result.returncode != 0 and "Traceback" not in result.stderr + result.stdout
    assert len(result.stderr.splitlines()) == 1 and error_lines(result.stderr), result.stderr
    assert listing(disk) == before, "reindex left something behind or changed the bag"

    (disk / "filler").unlink()
    assert microdubins("bag", "reindex", str(bag)).returncode == 0
    with BagReader(bag) as reader:
        assert reader.message_count == kept > 0


@pytest.mark.ros
@pytest.mark.parametrize("output", ["new", "new/sub"])
def test_record_into_full_disk(disk: Path, output: str) -> None:
    fill(disk)
    before = listing(disk)
    result = microdubins("record", "-o", str(disk / output), "-a", timeout=30)
    print(result.stdout, result.stderr)
    assert result.returncode != 0 and "Traceback" not in result.stderr + result.stdout
    assert len(result.stderr.splitlines()) == 1 and error_lines(result.stderr), result.stderr
    assert "disk" in result.stderr or "space" in result.stderr
    assert listing(disk) == before, "record left a folder or file behind"
