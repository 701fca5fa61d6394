"""SIGKILL mid-recording, then ``bag reindex``: every message of a finished chunk survives."""
from __future__ import annotations

import io
import signal
from pathlib import Path

import pytest
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from helpers import microdubins, stop, wait_for_line, wait_until
from microdubins_ros.bag.reader import BagReader

pytestmark = pytest.mark.ros


def finished_chunk_messages(data: bytes) -> int:
    """Messages inside the complete chunks of a (possibly cut) file snapshot."""
    count = 0
    try:
        for record in StreamReader(io.BytesIO(data), emit_chunks=True).records:
            if isinstance(record, Chunk):
                count += sum(isinstance(r, Message) for r in breakup_chunk(record))
    except Exception:  # noqa: BLE001 - the cut tail
        pass
    return count


def test_sigkill_then_reindex(tmp_path: Path, procs) -> None:
    bag = tmp_path / "killed"
    rec = procs.recorder("-p", f"output:={bag}", "-p", "topics:=[/robots/poses,/field]",
                         "-p", "chunk_max_age:=0.2", "-p", "topic_polling_interval:=0.05")
    wait_for_line(rec, "recording to")
    pub = procs.publisher("--count", "2000", "--period", "0.002", "--need", "/robots/poses", "/field")
    wait_for_line(pub, "publishing")
    # within 3 s the recorder has closed chunks (by age, 0.2 s) holding more than 100 messages
    snapshot = wait_until(lambda: (data := (bag / "killed_0.mcap").read_bytes())
                          and finished_chunk_messages(data) > 100 and data, 3.0)
    assert snapshot, "recorder should have closed chunks by age within 3 s"
    assert pub.poll() is None  # killed mid-recording: the publisher (4 s of messages) still runs
    rec.send_signal(signal.SIGKILL)
    rec.wait(timeout=10)
    stop(pub, signal.SIGTERM)
    assert not (bag / "metadata.yaml").exists()
    before = finished_chunk_messages(snapshot)
    assert before > 100
    info = microdubins("bag", "info", str(bag))
    assert info.returncode == 2 and "reindex" in info.stderr and len(info.stderr.splitlines()) == 1

    result = microdubins("bag", "reindex", str(bag))
    assert result.returncode == 0, result.stderr
    assert (bag / "metadata.yaml").exists()
    with BagReader(bag) as reader:
        messages = list(reader.messages())
        assert reader.message_count == len(messages) >= before
    per_topic: dict[str, int] = {}
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory  # decode to check the order and values
    for m in messages:
        per_topic[m.topic] = per_topic.get(m.topic, 0) + 1
    assert set(per_topic) == {"/robots/poses", "/field"}
    with BagReader(bag) as reader:
        topic = reader.topics["/robots/poses"]
        decode = DecoderFactory().decoder_for("cdr", Schema(
            id=1, name=topic.type, encoding=topic.schema_encoding,
            data=topic.schema_text.encode()))
        xs = [decode(m.data).poses[1].position.x for m in reader.messages(["/robots/poses"])]
    assert xs == [0.001 * i + 1 for i in range(len(xs))]   # a gap-free prefix, in order
    assert microdubins("bag", "info", str(bag)).returncode == 0
