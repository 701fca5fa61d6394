"""`microdubins topics` and `echo` take ros2 topic's flags with ros2's meaning.

A private-context node publishes (a thread, every 50 ms): a reliable /md_flags/chatter String,
a best-effort /md_flags/poses PoseArray, a transient_local /md_flags/latched String (once),
a hidden /md_flags/_hidden String; it subscribes to /md_flags/listened. The tools run as
child processes against it; the QoS choice is also checked without DDS."""
from __future__ import annotations

import threading
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

import pytest
from geometry_msgs.msg import Pose, PoseArray
from rclpy import qos
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from helpers import PrivateNode, microdubins, microdubins_many, wait_until
from microdubins_ros.commands import echo

NS = "/md_flags"
WAIT = "4"                   # discovery seconds for `topics` (the machine is shared, and
                             # three start at once: a late one is found ~3 s on)


def poses() -> PoseArray:
    msg = PoseArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 2
    msg.header.frame_id = "map"
    a, b = Pose(), Pose()
    a.position.x, a.position.y = 1.0, 2.0
    b.position.x, b.position.y = 3.0, 4.0
    msg.poses = [a, b]
    return msg


@pytest.fixture(scope="module")
def graph() -> Iterator[PrivateNode]:
    node = PrivateNode("md_flags_graph")
    stop = threading.Event()
    try:
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        chatter = node.node.create_publisher(String, f"{NS}/chatter", reliable)
        best_effort = node.node.create_publisher(
            PoseArray, f"{NS}/poses", QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
        latched = node.node.create_publisher(String, f"{NS}/latched", QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL))
        hidden = node.node.create_publisher(String, f"{NS}/_hidden", reliable)
        node.node.create_subscription(String, f"{NS}/listened", lambda _: None, reliable)
        latched.publish(String(data="latched once"))

        def publish() -> None:
            while not stop.wait(0.05):
                chatter.publish(String(data="hello 7"))
                best_effort.publish(poses())
                hidden.publish(String(data="hidden"))

        thread = threading.Thread(target=publish, daemon=True)
        thread.start()
        yield node
    finally:
        stop.set()
        node.close()


def run(*argvs: tuple[str, ...]):
    """The command lines of one test, run concurrently (each pays start-up and discovery)."""
    return microdubins_many(*argvs, timeout=60)


def ok(r):
    assert r.returncode == 0, r
    return r


def fails(status: int, r, words: str = ""):
    assert r.returncode == status, r
    assert "Traceback" not in r.stderr and words in r.stderr, r.stderr
    if status == 2:
        assert len(r.stderr.strip().splitlines()) <= 2, r.stderr   # usage line + one error
    return r


def in_process(*args: str, capsys, monkeypatch) -> SimpleNamespace:
    """``microdubins ARGS`` in this process, for command lines refused before any ROS context
    (one that reaches ``make_node`` fails the test): returncode, stdout, stderr."""
    from microdubins_ros.cli import main
    from microdubins_ros.commands import graph as graph_module

    def no_ros(*_a, **_k):
        raise AssertionError(f"{args} reached ROS (make_node)")
    monkeypatch.setattr(graph_module, "make_node", no_ros)
    capsys.readouterr()
    try:
        status = main(list(args))
    except SystemExit as exc:      # argparse's own errors and --help
        status = exc.code
    out, err = capsys.readouterr()
    return SimpleNamespace(returncode=status, stdout=out, stderr=err)


# -- topics ----------------------------------------------------------------------------------
@pytest.mark.ros
def test_topics_names_by_default_and_types_with_t(graph) -> None:
    names, typed, show = run(("topics", "--wait", WAIT), ("topics", "-t", "--wait", WAIT),
                             ("topics", "--show-types", "--no-daemon", "--spin-time", WAIT))
    names = ok(names).stdout.splitlines()
    assert f"{NS}/chatter" in names and f"{NS}/poses" in names and f"{NS}/listened" in names
    assert not any("[" in n for n in names)
    assert f"{NS}/_hidden" not in names
    typed = ok(typed).stdout.splitlines()
    assert f"{NS}/chatter [std_msgs/msg/String]" in typed
    assert f"{NS}/poses [geometry_msgs/msg/PoseArray]" in typed
    assert f"{NS}/poses [geometry_msgs/msg/PoseArray]" in ok(show).stdout.splitlines()


@pytest.mark.ros
def test_topics_hidden_count_and_verbose(graph) -> None:
    hidden, count, verbose = run(("topics", "--include-hidden-topics", "--wait", WAIT),
                                 ("topics", "-c", "--include-hidden-topics", "--wait", WAIT),
                                 ("topics", "-v", "--wait", WAIT))
    hidden = ok(hidden).stdout.splitlines()
    assert f"{NS}/_hidden" in hidden
    count = ok(count).stdout.strip()
    assert count.isdigit() and int(count) >= 5      # our five, /rosout, /parameter_events...
    out = ok(verbose).stdout
    published, subscribed = out.split("Subscribed topics:")
    assert published.startswith("Published topics:\n")
    assert f" * {NS}/chatter [std_msgs/msg/String] 1 publisher\n" in published
    assert f" * {NS}/listened [std_msgs/msg/String] 1 subscriber\n" in subscribed
    assert f"{NS}/listened" not in published and f"{NS}/_hidden" not in out


# -- echo ------------------------------------------------------------------------------------
@pytest.mark.ros
def test_echo_positional_type_and_field(graph) -> None:
    r = run(("echo", f"{NS}/chatter", "std_msgs/msg/String", "--once"),
            ("echo", f"{NS}/chatter", "--no-daemon", "--spin-time", "10", "--once"),
            ("echo", f"{NS}/chatter", "--field", "data", "--once"),
            ("echo", f"{NS}/poses", "geometry_msgs/msg/PoseArray", "--field", "header.frame_id",
             "--once"),
            ("echo", f"{NS}/poses", "--field", "header.stamp", "--once"),
            # a type given: no discovery wait, so a topic nobody publishes yet just times out
            ("echo", f"{NS}/nobody", "std_msgs/msg/String", "--timeout", "1"))
    out = ok(r[0]).stdout
    assert out == "data: hello 7\n---\n"
    assert ok(r[1]).stdout == out
    assert ok(r[2]).stdout == "hello 7\n---\n"
    assert ok(r[3]).stdout == "map\n---\n"
    out = ok(r[4]).stdout
    assert out == "sec: 1\nnanosec: 2\n---\n"
    fails(1, r[5], words="nothing on")


@pytest.mark.ros
def test_echo_csv_no_arr_no_str(graph) -> None:
    r = run(("echo", f"{NS}/poses", "--csv", "--once"),
            ("echo", f"{NS}/poses", "--csv", "--no-arr", "--no-str", "--once"),
            ("echo", f"{NS}/poses", "--no-arr", "--once"),
            ("echo", f"{NS}/chatter", "--no-str", "--once"))
    out = ok(r[0]).stdout
    assert out == ("1,2,map,1.0,2.0,0.0,0.0,0.0,0.0,1.0,3.0,4.0,0.0,0.0,0.0,0.0,1.0\n")
    out = ok(r[1]).stdout
    assert out == "1,2,<string length: <3>>,<sequence type: geometry_msgs/msg/Pose, length: 2>\n"
    out = ok(r[2]).stdout
    assert "poses: '<sequence type: geometry_msgs/msg/Pose, length: 2>'\n" in out
    assert "frame_id: map\n" in out and "position" not in out
    out = ok(r[3]).stdout
    assert out == "data: '<string length: <7>>'\n---\n"


@pytest.mark.slow
@pytest.mark.ros
def test_echo_qos_flags_have_ros2_meaning(graph) -> None:
    latched_subscribers = lambda: graph.node.count_subscribers(f"{NS}/latched")  # noqa: E731
    with ThreadPoolExecutor(max_workers=4) as pool:
        def start(*args: str):
            return pool.submit(microdubins, *args, timeout=60)
        follow = start("echo", f"{NS}/latched", "--once", "--timeout", "10")
        best_effort = start("echo", f"{NS}/poses", "--qos-reliability", "reliable", "--once",
                            "--timeout", "2")
        sensor = start("echo", f"{NS}/poses", "--qos-profile", "sensor_data", "--qos-depth", "3",
                       "--qos-history", "keep_last", "--qos-reliability", "best_effort", "--once")
        # The other subscribers of /md_flags/latched start once the first has subscribed (its
        # QoS chosen): had it seen the topic through one of them before the publisher, it
        # would have had no publisher's QoS to follow and missed the latched message.
        wait_until(lambda: latched_subscribers() > 0 or follow.done(), 30)
        volatile = start("echo", f"{NS}/latched", "--qos-durability", "volatile",
                         "--qos-reliability", "reliable", "--once", "--timeout", "2")
        latched = start("echo", f"{NS}/latched", "--qos-profile", "services_default",
                        "--qos-durability", "transient_local", "--once", "--timeout", "10")
    # no override: reliability and durability follow the publishers (the latched one arrives)
    assert ok(follow.result()).stdout == "data: latched once\n---\n"
    # an override builds the profile from the preset and the overrides, nothing matched:
    # a volatile subscriber misses the latched message, a reliable one the best-effort topic
    fails(1, volatile.result(), words="nothing on")
    fails(1, best_effort.result(), words="nothing on")
    ok(sensor.result())
    ok(latched.result())


@pytest.mark.slow
@pytest.mark.ros
def test_echo_truncation_filter_info_raw(graph) -> None:
    r = run(("echo", f"{NS}/chatter", "-l", "3", "--once"),
            ("echo", f"{NS}/chatter", "--truncate-length", "3", "--csv", "--once"),
            ("echo", f"{NS}/poses", "--max-items", "1", "-f", "--once"),
            ("echo", f"{NS}/poses", "--max-items", "1", "--once"),
            ("echo", f"{NS}/chatter", "--filter", "m.data.startswith('hello')", "--once"),
            ("echo", f"{NS}/chatter", "--filter", "m.data == 'other'", "--once", "--timeout", "2"),
            ("echo", f"{NS}/chatter", "--field", "data", "--filter", "len(m) == 7", "--once"),
            ("echo", f"{NS}/chatter", "-i", "--once"),
            ("echo", f"{NS}/chatter", "--include-message-info", "--csv", "--once"),
            ("echo", f"{NS}/chatter", "--flow-style", "--once"),
            ("echo", f"{NS}/poses", "--flow-style", "--no-arr", "--once"),
            ("echo", f"{NS}/chatter", "--raw", "--once", "--no-lost-messages"))
    assert ok(r[0]).stdout == "data: hel...\n---\n"
    assert ok(r[1]).stdout == "hel...\n"
    out = ok(r[2]).stdout
    assert out.count("position:") == 2 and "more" not in out
    out = ok(r[3]).stdout
    assert out.count("position:") == 1 and "- '...' # 1 more" in out
    assert ok(r[4]).stdout == "data: hello 7\n---\n"
    fails(1, r[5], words="nothing on")
    assert ok(r[6]).stdout == "hello 7\n---\n"
    out = ok(r[7]).stdout
    info, data, rest = out.split("---\n")
    assert "source_timestamp:" in info and "received_timestamp:" in info and rest == ""
    assert data == "data: hello 7\n"
    line = ok(r[8]).stdout
    assert line.endswith(",hello 7\n") and len(line.split(",")) == 5
    assert ok(r[9]).stdout == "{data: hello 7}\n---\n"
    out = ok(r[10]).stdout
    assert out == ("{header: {stamp: {sec: 1, nanosec: 2}, frame_id: map}, "
                   "poses: '<sequence type: geometry_msgs/msg/Pose, length: 2>'}\n---\n")
    out = ok(r[11]).stdout
    assert out.startswith("b'\\x00\\x01\\x00\\x00") and out.endswith("'\n---\n"), out


@pytest.mark.ros
@pytest.mark.parametrize("args, words", [
    (("-l", "0"), "--truncate-length: must be >= 1"),
    (("--filter", "m.("), "invalid --filter expression"),
    (("--raw", "--field", "data"), "--raw prints the serialized bytes"),
    (("--qos-profile", "fast"), "invalid choice: 'fast'"),
    (("--qos-reliability", "sometimes"), "invalid choice"),
    (("--qos-durability", "latched"), "invalid choice"),
    (("--qos-history", "all"), "invalid choice"),
    (("--qos-depth", "-1"), "--qos-depth: must be >= 0"),
    (("std_msgs/msg/Nope",), "std_msgs/msg/Nope"),
    (("std_msgs/msg/String", "--field", "nope"), "invalid --field 'nope'"),
    (("std_msgs/msg/String", "--field", ".."), "invalid --field value"),
])
def test_echo_bad_arguments_exit_2(args, words, capsys, monkeypatch) -> None:
    # refused before any ROS context: run in this process (no interpreter start-up per case)
    fails(2, in_process("echo", f"{NS}/chatter", *args, "--timeout", "1", capsys=capsys,
                        monkeypatch=monkeypatch), words=words)


@pytest.mark.ros
def test_bag_info_flags_in_help(capsys, monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "80")          # argparse's width, as in a child with pipes
    out = ok(in_process("bag", "info", "--help", capsys=capsys, monkeypatch=monkeypatch)).stdout
    assert "-t, --topic-name" in out and "-v, --verbose" in out


# -- the QoS choice, without DDS -------------------------------------------------------------
def test_qos_choices_are_rclpys() -> None:
    assert echo.QOS_PROFILES == tuple(qos.QoSPresetProfiles.short_keys())
    assert echo.QOS_HISTORY == tuple(qos.QoSHistoryPolicy.short_keys())
    assert echo.QOS_RELIABILITY == tuple(qos.QoSReliabilityPolicy.short_keys())
    assert echo.QOS_DURABILITY == tuple(qos.QoSDurabilityPolicy.short_keys())
    assert echo.QOS_LIVELINESS == tuple(qos.QoSLivelinessPolicy.short_keys())


def _args(**kw):
    base = dict(qos_profile="sensor_data", qos_depth=None, qos_history=None, qos_reliability=None,
                qos_durability=None, qos_liveliness=None,
                qos_liveliness_lease_duration_seconds=None)
    return SimpleNamespace(**{**base, **kw})


def _pub(reliability, durability):
    return SimpleNamespace(qos_profile=QoSProfile(depth=1, reliability=reliability,
                                                  durability=durability))


def test_choose_qos_matches_publishers_unless_overridden() -> None:
    R, B = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
    T, V = DurabilityPolicy.TRANSIENT_LOCAL, DurabilityPolicy.VOLATILE
    p = echo.choose_qos(_args(), [])
    assert (p.reliability, p.durability, p.depth) == (B, V, 5)    # sensor_data as it is
    p = echo.choose_qos(_args(), [_pub(R, T), _pub(R, T)])
    assert (p.reliability, p.durability, p.depth) == (R, T, 5)
    p = echo.choose_qos(_args(), [_pub(R, T), _pub(B, V)])
    assert (p.reliability, p.durability) == (B, V)
    p = echo.choose_qos(_args(qos_depth=42), [_pub(R, T)])       # an override: no matching
    assert (p.reliability, p.durability, p.depth) == (B, V, 42)
    p = echo.choose_qos(_args(qos_profile="default", qos_durability="transient_local"), [])
    assert (p.reliability, p.durability, p.depth) == (R, T, 10)
    p = echo.choose_qos(_args(qos_profile="system_default", qos_durability="transient_local"), [])
    assert p.durability == T and p.depth >= 1                   # ros2: depth 0 -> 1 if latched
