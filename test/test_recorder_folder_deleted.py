"""A bag folder deleted (or moved) while the recorder writes it (issue 23, item 10): the recorder
notices within its chunk timer's period, says so in one error line (not the full disk's advice
to run ``bag reindex`` after freeing space), stops and exits 1, as on a full disk; nothing is
re-created where the folder was."""
from __future__ import annotations

import shutil
import subprocess
import time
from pathlib import Path

import pytest

from helpers import PYTHON, ROOT, ros_env, wait_until
from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.writer import BagWriter

TOPIC = "/deleted_bag_filler"


def error_lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if "[ERROR]" in line or "[FATAL]" in line]


@pytest.mark.ros
@pytest.mark.slow
def test_recorder_stops_at_once_when_its_bag_folder_is_deleted(tmp_path: Path) -> None:
    import rclpy
    from std_msgs.msg import String

    bag, log = tmp_path / "bag", tmp_path / "recorder.log"
    context = rclpy.Context()
    rclpy.init(context=context)
    with open(log, "wb") as out:
        rec = subprocess.Popen(
            [PYTHON, "-m", "microdubins_ros.nodes.recorder", "--ros-args", "-p", f"output:={bag}",
             "-p", f"topics:=[{TOPIC}]", "-p", "chunk_max_age:=0.2", "-p", "topic_polling_interval:=0.05"],
            cwd=ROOT, env=ros_env(), stdout=out, stderr=out)
        try:
            node = rclpy.create_node("deleted_bag_filler", context=context)
            pub = node.create_publisher(String, TOPIC, 10)
            first = bag / "bag_0.mcap"
            msg = String(data="x" * 1000)

            def publish_until(done: object, timeout: float) -> None:
                deadline = time.monotonic() + timeout
                while not done() and rec.poll() is None:   # type: ignore[operator]
                    assert time.monotonic() < deadline, log.read_text()
                    pub.publish(msg)
                    time.sleep(0.01)

            wait_until(lambda: pub.get_subscription_count() > 0 or rec.poll() is not None, 30)
            # a chunk on disk: the recording is well under way
            publish_until(lambda: first.exists() and first.stat().st_size > 5000, 30)
            shutil.rmtree(bag)
            deleted = time.monotonic()
            publish_until(lambda: error_lines(log.read_text()), 30)
            noticed = time.monotonic() - deleted
            rc = rec.wait(timeout=30)
            exited = time.monotonic() - deleted
        finally:
            rclpy.try_shutdown(context=context)
            if rec.poll() is None:
                rec.kill()
                rec.wait()
    text = log.read_text()
    print(text)
    assert "Traceback" not in text
    (line,) = error_lines(text)
    assert f"bag folder '{bag}' was deleted while recording" in line and "reindex" not in line, line
    print(f"said so {noticed:.2f} s and exited {exited:.2f} s after the deletion")
    assert noticed < 3.0, f"the recorder said so {noticed:.1f} s after the folder was deleted"
    assert rc == 1, f"exit status {rc} ({exited:.1f} s after the deletion)"
    assert not bag.exists(), "something was re-created where the bag was"


def test_writer_stops_when_its_folder_is_moved(tmp_path: Path) -> None:
    bag, moved = tmp_path / "bag", tmp_path / "moved"
    writer = BagWriter(bag, chunk_size=2000).open()
    topic = writer.add_topic("/x", "std_msgs/msg/String", [QosProfile()])
    for i in range(20):
        writer.write(topic, b"\x00\x01\x00\x00\x02\x00\x00\x00a\x00" + bytes(200), 10**9 + i, 10**9)
    writer.check_in_place()             # still there: nothing happens
    bag.rename(moved)
    with pytest.raises(BagError, match="deleted or moved while recording: recording stopped after"):
        writer.check_in_place()
    with pytest.raises(BagError, match="recording stopped"):
        writer.write(topic, b"", 2 * 10**9, 10**9)
    with pytest.raises(BagError) as closed:
        writer.close()
    assert "reindex" not in str(closed.value) and not bag.exists()
    with BagReader(moved / "bag_0.mcap") as reader:    # the open file was finished where it is
        assert reader.message_count == 20


def test_a_split_into_a_deleted_folder_ends_with_the_deleted_line(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    writer = BagWriter(bag, max_bag_size=3000, chunk_size=1000).open()
    topic = writer.add_topic("/x", "std_msgs/msg/String", [QosProfile()])
    shutil.rmtree(bag)
    with pytest.raises(BagError):           # the split cannot create the next file
        for i in range(100):
            writer.write(topic, bytes(500), 10**9 + i, 10**9)
    with pytest.raises(BagError, match="was deleted or moved while recording") as closed:
        writer.close()
    assert "reindex" not in str(closed.value) and not bag.exists()
