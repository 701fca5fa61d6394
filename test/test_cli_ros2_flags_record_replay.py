"""``record`` and ``replay`` accept ``ros2 bag record`` / ``ros2 bag play`` (Jazzy) flags with
their meaning: bad combinations exit 2 with one line; each accepted flag does what ros2 does
(storage presets choose MCAP chunk compression, the recorder starts paused and resumes through
its service, QoS overrides reach the subscription / publisher, services are recorded as their
event topics, replay filters, remaps and stops at --playback-duration / --playback-until-*)."""
from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from std_srvs.srv import Empty, Trigger

from helpers import PYTHON, PrivateNode, _reader, microdubins_here, stop
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.reader import BagReader
from microdubins_ros.bag.writer import CHUNK_SIZE, BagWriter
from microdubins_ros.cli import main as cli_main
from microdubins_ros.commands.record import storage_options

T0 = 1_700_000_000_000_000_000
GAP_NS = 100_000_000


def one_line_exit_2(*argv: str, capsys: pytest.CaptureFixture[str]) -> str:
    """Run the CLI in-process (nothing here reaches ROS); assert exit 2 and one stderr line."""
    try:
        rc = cli_main(list(argv))
    except SystemExit as exc:      # argparse
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2, (argv, err)
    assert len(err.strip().splitlines()) == 1, err
    return err


# ---- record: refused combinations (ros2bag's rules) ------------------------------------------

@pytest.mark.ros
@pytest.mark.parametrize("argv, words", [
    (["-a", "-s", "sqlite3"], "invalid choice"),
    (["-a", "--compression-format", "zstd"], "without --compression-mode"),
    (["-a", "--compression-mode", "file", "--compression-format", "zstd"], "not supported"),
    (["-a", "--compression-mode", "message", "--compression-format", "zstd"], "message"),
    (["--topics", "/a", "--exclude-topics", "/b"], "--exclude-topics needs"),
    (["--topics", "/a", "--exclude-services", "/s"], "--exclude-services needs"),
    (["--topics", "/a", "--exclude-regex", "x"], "--exclude-regex needs"),
    (["-a", "-p", "5"], "polling-interval"),
    (["-a", "-p", "0.5"], "invalid int"),
    (["-a", "--max-cache-size", "-1"], "max-cache-size"),
    (["-a", "--node-name", "my-rec"], "node name"),
    (["-a", "--storage-preset-profile", "brotli"], "invalid choice"),
    ([], "nothing to record"),
])
def test_record_refuses(tmp_path: Path, capsys, argv: list[str], words: str) -> None:
    err = one_line_exit_2("record", "-o", str(tmp_path / "bag"), *argv, capsys=capsys)
    assert words in err
    assert not (tmp_path / "bag").exists()


@pytest.mark.ros
def test_record_refuses_bad_files(tmp_path: Path, capsys) -> None:
    cases = {"compression: Brotli\n": "Zstd", "chunkSize: 10\n": "chunkSize",
             "noChunking: maybe\n": "true or false", "colour: red\n": "not an MCAP writer option",
             "[1, 2]\n": "mapping"}
    for i, (text, words) in enumerate(cases.items()):
        cfg = tmp_path / f"c{i}.yaml"
        cfg.write_text(text)
        err = one_line_exit_2("record", "-a", "-o", str(tmp_path / "bag"),
                              "--storage-config-file", str(cfg), capsys=capsys)
        assert words in err, err
    for text, words in {"/a: {reliability: sometimes, depth: 1}\n": "reliability",
                        "/a: {reliability: reliable}\n": "history and/or depth",
                        "/a: {depth: -1}\n": "depth", "/a: {depth: 1, speed: 3}\n": "speed",
                        "/a: {depth: 1, deadline: {sec: 1}}\n": "sec and nsec"}.items():
        qos = tmp_path / "qos.yaml"
        qos.write_text(text)
        err = one_line_exit_2("record", "-a", "-o", str(tmp_path / "bag"),
                              "--qos-profile-overrides-path", str(qos), capsys=capsys)
        assert words in err, err
    err = one_line_exit_2("record", "-a", "-o", str(tmp_path / "bag"),
                          "--qos-profile-overrides-path", str(tmp_path / "none.yaml"),
                          capsys=capsys)
    assert "cannot read" in err
    assert not (tmp_path / "bag").exists()


def test_storage_presets_and_config_file(tmp_path: Path, capsys) -> None:
    """rosbag2_storage_mcap: preset first, the config file laid over it."""
    assert storage_options("none", "") == ("none", CHUNK_SIZE)
    assert storage_options("zstd_fast", "") == ("zstd", CHUNK_SIZE)
    assert storage_options("zstd_small", "") == ("zstd", 4 * 1024 * 1024)
    assert storage_options("fastwrite", "") == ("none", CHUNK_SIZE)
    cfg = tmp_path / "mcap.yaml"
    cfg.write_text("compression: Lz4\nchunkSize: 65536\nnoChunkCRC: true\n")
    assert storage_options("zstd_small", str(cfg)) == ("lz4", 65536)
    assert capsys.readouterr().err == ""
    cfg.write_text("compression: Zstd\ncompressionLevel: Slowest\nnoChunking: true\n")
    assert storage_options("none", str(cfg)) == ("zstd", CHUNK_SIZE)
    warning = capsys.readouterr().err
    assert "compressionLevel, noChunking not applied" in warning and len(warning.splitlines()) == 1


# ---- record: the flags at work --------------------------------------------------------------

class Talker(PrivateNode):
    """Publishes String on /flags/a, /flags/b and serves /flags/srv (Trigger, introspection
    on: rclpy publishes /flags/srv/_service_event); also calls the recorder's services."""

    def __init__(self) -> None:
        super().__init__("flags_talker")
        from rclpy.service_introspection import ServiceIntrospectionState
        self.pubs = {t: self.node.create_publisher(String, t, 10) for t in ("/flags/a", "/flags/b")}
        self.srv = self.node.create_service(Trigger, "/flags/srv", self._answer)
        self.srv.configure_introspection(self.node.get_clock(), QoSProfile(depth=10),
                                         ServiceIntrospectionState.CONTENTS)
        self.sent = 0

    @staticmethod
    def _answer(request: Any, response: Any) -> Any:
        response.success, response.message = True, "ok"
        return response

    def publish(self) -> None:
        for topic, pub in self.pubs.items():
            pub.publish(String(data=f"{topic} {self.sent}"))
        self.sent += 1

    def call(self, srv_type: Any, name: str, request: Any) -> Any:
        cli = self.node.create_client(srv_type, name)
        try:
            assert self.spin_until(cli.service_is_ready, 20), f"{name} not served"
            future = cli.call_async(request)
            assert self.spin_until(future.done, 10), f"{name}: no answer"
            return future.result()
        finally:
            self.node.destroy_client(cli)


@pytest.fixture
def talker():
    node = Talker()
    try:
        yield node
    finally:
        node.close()


@pytest.mark.ros
def test_record_flags_at_work(tmp_path: Path, talker: Talker, procs) -> None:
    qos = tmp_path / "qos.yaml"
    qos.write_text("/flags/a: {history: keep_last, depth: 7, reliability: best_effort}\n")
    bag = tmp_path / "bag"
    proc = procs.start([PYTHON, "-m", "microdubins_ros.cli", "record", "-o", str(bag), "-s", "mcap",
                        "--all-topics", "--exclude-topics", "/flags/b", "--services", "/flags/srv",
                        "-p", "50", "--storage-preset-profile", "zstd_small", "--max-cache-size",
                        "0", "--qos-profile-overrides-path", str(qos), "--start-paused",
                        "--node-name", "flag_recorder"])
    err = _reader(proc)
    node = talker.node
    written = talker.recorder_written("flag_recorder")

    def recorder_subscribed() -> bool:
        infos = [i for t in ("/flags/a", "/flags/srv/_service_event")
                 for i in node.get_subscriptions_info_by_topic(t) if i.node_name == "flag_recorder"]
        return len(infos) == 2
    client = node.create_client(Trigger, "/flags/srv")
    assert talker.spin_until(client.service_is_ready, 20)
    # The event topic exists once a call was made; the recorder then subscribes to it.
    future = client.call_async(Trigger.Request())
    assert talker.spin_until(future.done, 10)
    assert talker.spin_until(recorder_subscribed, 30), "".join(err)
    a_sub = [i for i in node.get_subscriptions_info_by_topic("/flags/a")
             if i.node_name == "flag_recorder"][0]
    assert a_sub.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT  # the override
    assert not [i for i in node.get_subscriptions_info_by_topic("/flags/b")
                if i.node_name == "flag_recorder"]                        # --exclude-topics

    assert talker.call(Trigger, "/flag_recorder/is_paused", Trigger.Request()).success
    for _ in range(5):                          # paused: not written
        talker.publish()
        talker.spin_until(lambda: False, 0.02)
    # a round trip after the paused messages: the recorder has taken them before the resume
    assert talker.call(Trigger, "/flag_recorder/is_paused", Trigger.Request()).success
    talker.call(Empty, "/flag_recorder/resume", Empty.Request())
    assert not talker.call(Trigger, "/flag_recorder/is_paused", Trigger.Request()).success
    paused_sent = talker.sent
    for _ in range(20):
        talker.publish()
        talker.spin_until(lambda: False, 0.02)
    future = client.call_async(Trigger.Request())
    assert talker.spin_until(future.done, 10)
    # stop once the recorder's status shows what the checks below need written (no fixed wait)
    talker.spin_until(lambda: written().get("/flags/a", 0) >= 15
                      and written().get("/flags/srv/_service_event", 0) >= 2, 30)
    node.destroy_client(client)
    rc, _, text = stop(proc, signal.SIGINT, timeout=20)
    assert rc == 0, text

    with BagReader(bag) as reader:
        messages = list(reader.messages())
        compressions = set().union(*(f.compressions for f in reader.file_summaries))
    by_topic: dict[str, list[Any]] = {}
    for m in messages:
        by_topic.setdefault(m.topic, []).append(m)
    assert "/flags/b" not in by_topic
    from rclpy.serialization import deserialize_message
    numbers = [int(deserialize_message(m.data, String).data.split()[-1]) for m in by_topic["/flags/a"]]
    assert len(numbers) >= 15 and min(numbers) >= paused_sent, f"written while paused: {numbers}"
    assert by_topic["/flags/srv/_service_event"][0].type == "std_srvs/srv/Trigger_Event"
    assert compressions == {"zstd"}                      # zstd_small: zstd chunks
    with open(next(bag.glob("*.mcap")), "rb") as f:      # rosbag2's metadata: no file compression
        meta = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    assert "compression_format: ''" in meta["rosbag2"]["serialized_metadata"]


# ---- replay: filters, remap, QoS override, duration / until --------------------------------

@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("flags") / "play"
    volatile = [QosProfile(reliability="reliable", durability="volatile")]
    with BagWriter(folder) as w:
        ids = {t: w.add_topic(t, "std_msgs/msg/String", volatile) for t in ("/p/a", "/p/b")}
        event = w.add_topic("/p/srv/_service_event", "std_srvs/srv/Trigger_Event", volatile)
        for i in range(10):
            for topic, tid in ids.items():
                w.write(tid, serialize_message(String(data=f"{topic} {i}")), T0 + i * GAP_NS, T0)
            ev = Trigger.Event()
            ev.info.sequence_number = i
            w.write(event, serialize_message(ev), T0 + i * GAP_NS + 1, T0)
    return folder


class Listener(PrivateNode):
    def __init__(self, topics: dict[str, tuple[Any, QoSProfile]]) -> None:
        super().__init__("flags_listener")
        self.got: dict[str, list[Any]] = {t: [] for t in topics}
        for topic, (cls, qos) in topics.items():
            self.node.create_subscription(cls, topic, self.got[topic].append, qos)


def _play(bag: Path, procs, listener: Listener, *args: str) -> str:
    proc = procs.replay(str(bag), *args)
    listener.spin_while(proc, timeout=40)
    rc, _, err = stop(proc, timeout=10)
    assert rc == 0, err
    return err


@pytest.mark.ros
def test_replay_select_remap_override_duration(bag: Path, procs, tmp_path: Path) -> None:
    qos = tmp_path / "qos.yaml"   # recorded volatile; offered transient_local by the override
    qos.write_text("/p/a: {history: keep_last, depth: 20, reliability: reliable, "
                   "durability: transient_local}\n")
    latched = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    plain = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
    listener = Listener({"/renamed": (String, latched), "/p/b": (String, plain),
                         "/p/srv/_service_event": (Trigger.Event, plain)})
    try:
        _play(bag, procs, listener, "-e", "^/p/", "--exclude-topics", "/p/b",
              "--exclude-services", "/p/srv", "-m", "/p/a:=/renamed",
              "--qos-profile-overrides-path", str(qos), "--playback-duration", "0.45",
              "--wait-for-subscribers", "/p/a")
        # A transient_local subscriber matches only the override's offer; duration 0.45 s of
        # bag time from the start keeps messages 0..4.
        assert [m.data for m in listener.got["/renamed"]] == [f"/p/a {i}" for i in range(5)]
        assert listener.got["/p/b"] == [] and listener.got["/p/srv/_service_event"] == []
    finally:
        listener.close()


@pytest.mark.ros
def test_replay_services_and_until(bag: Path, procs) -> None:
    plain = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
    listener = Listener({"/p/a": (String, plain), "/p/srv/_service_event": (Trigger.Event, plain)})
    try:
        _play(bag, procs, listener, "--services", "/p/srv", "-x", "nothing",
              "--playback-until-nsec", str(T0 + 3 * GAP_NS + 1),
              "--wait-for-subscribers", "/p/srv/_service_event")
        assert [e.info.sequence_number for e in listener.got["/p/srv/_service_event"]] == [0, 1, 2, 3]
        assert listener.got["/p/a"] == []                 # --services alone: no topics
    finally:
        listener.close()


def test_playback_end_as_rosbag2_combines_duration_and_until() -> None:
    from argparse import Namespace

    from microdubins_ros.commands.replay import _end_ns

    def end(duration: float = -1.0, sec: float = -1.0, nsec: int = -1) -> int | None:
        return _end_ns(T0, Namespace(playback_duration=duration, playback_until_sec=sec,
                                     playback_until_nsec=nsec))
    assert end() is None
    assert end(0.5) == T0 + 500_000_000
    assert end(nsec=T0 + 7) == T0 + 7 and end(sec=(T0 + 10**9) / 1e9) == T0 + 10**9
    assert end(0.5, nsec=T0 + 7) == T0 + 500_000_000          # the later end
    assert end(0.5, nsec=T0 + 10**9) == T0 + 10**9
    assert end(0.0) == -1 and end(0.0, nsec=T0) == T0          # duration 0 alone: nothing


@pytest.mark.ros
@pytest.mark.parametrize("argv, words", [
    (["-m", "/p/a"], "OLD:=NEW"),
    (["--playback-until-sec", "1", "--playback-until-nsec", "1"], "not allowed with"),
    (["--playback-duration", "nan"], "finite"),
    (["--qos-profile-overrides-path", "/nonexistent/q.yaml"], "cannot read"),
    (["-e", "("], "regex"),
])
def test_replay_refuses(bag: Path, capsys, argv: list[str], words: str) -> None:
    err = one_line_exit_2("replay", str(bag), *argv, capsys=capsys)
    assert words in err, err


def test_help_table_has_record_and_replay_rows() -> None:
    out = microdubins_here("--help").stdout
    assert "--compression-mode file|message refused" in out and "control services" in out
