"""Replay control while playing, like ``ros2 bag play``: the player's services (pause, resume,
toggle_paused, is_paused, play_next, set_rate and the ``rate`` parameter) and the keyboard
(SPACE, CURSOR_RIGHT/UP/DOWN) when stdin is a terminal, driven through a pty.

Each message is checked by its index: while paused exactly the messages asked for with
play_next arrive (reliable delivery keeps the order, so a message sent in between would show).
"""
from __future__ import annotations

import fcntl
import os
import pty
import subprocess
import termios
from pathlib import Path
from typing import Any

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from std_msgs.msg import String
from std_srvs.srv import Empty, Trigger

from helpers import PYTHON, ROOT, PrivateNode, _reader, ros_env, stop, wait_until
from microdubins_ros.bag.playback import PlaybackClock, PlaybackControl
from microdubins_ros.bag.qos import QosProfile
from microdubins_ros.bag.writer import BagWriter
from microdubins_ros.commands.replay import handle_keys

N = 20
GAP_NS = 200_000_000
T0 = 1_700_000_000_000_000_000
TOPIC = "/ctl/chatter"


def write_bag(folder: Path, gap_ns: int) -> Path:
    with BagWriter(folder) as w:
        tid = w.add_topic(TOPIC, "std_msgs/msg/String",
                          [QosProfile(reliability="reliable", durability="volatile")])
        for i in range(N):
            w.write(tid, serialize_message(String(data=str(i))), T0 + i * gap_ns, T0)
    return folder


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_bag(tmp_path_factory.mktemp("control") / "play", GAP_NS)


@pytest.fixture(scope="module")
def quick_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same N messages 50 ms apart: for a test that plays the rest after its key steps
    (while paused only the keys decide what is sent, whatever the gap)."""
    return write_bag(tmp_path_factory.mktemp("control") / "quick", GAP_NS // 4)


#: Player services whose repeated call changes nothing: asked again when no answer comes.
REPEATABLE = {"is_paused", "get_rate", "get_parameters", "set_rate", "pause", "resume", "seek", "stop"}


class Listener(PrivateNode):
    """Keeps the indices that arrive on TOPIC; calls the player's services."""

    def __init__(self) -> None:
        super().__init__("control_listener")
        self.got: list[int] = []
        self.clients: dict[str, Any] = {}
        self.node.create_subscription(
            String, TOPIC, lambda m: self.got.append(int(m.data)),
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))

    def call(self, srv_type: Any, name: str, request: Any = None) -> Any:
        """The answer of /player/<name>.  A client is kept per service and settles 0.5 s after it
        first finds the server: Fast DDS drops a reply (after 100 ms) whose reader the server has
        not matched yet, which a loaded machine's discovery can take; a query that still gets no
        answer is asked again (only those: a repeated burst or step would change the replay)."""
        cli = self.clients.get(name)
        if cli is None:
            cli = self.clients[name] = self.node.create_client(srv_type, f"/player/{name}")
            assert self.spin_until(cli.service_is_ready, 30), f"/player/{name} not served"
            self.spin_until(lambda: False, 0.5)
        assert self.spin_until(cli.service_is_ready, 30), f"/player/{name} not served"
        attempts = 3 if name in REPEATABLE else 1
        for _ in range(attempts):
            future = cli.call_async(request if request is not None else srv_type.Request())
            if self.spin_until(future.done, 10 / attempts):
                return future.result()
        raise AssertionError(f"/player/{name}: no answer")

    def wait_for(self, count: int, timeout: float = 20.0) -> list[int]:
        self.spin_until(lambda: len(self.got) >= count, timeout)
        return list(self.got)


@pytest.fixture
def listener():
    lis = Listener()
    try:
        yield lis
    finally:
        lis.close()


def rate_request(value: Any, kind: int = ParameterType.PARAMETER_DOUBLE) -> SetParameters.Request:
    v = ParameterValue(type=kind)
    if kind == ParameterType.PARAMETER_DOUBLE:
        v.double_value = value
    else:
        v.string_value = str(value)
    return SetParameters.Request(parameters=[Parameter(name="rate", value=v)])


def published(listener: Listener) -> int:
    """While paused: how many messages the player has published (is_paused's message)."""
    answer = listener.call(Trigger, "is_paused")
    assert answer.success, answer.message
    return int(answer.message.split(", ")[1].split()[0])


@pytest.mark.slow
@pytest.mark.ros
def test_services_pause_step_rate_resume(bag: Path, listener: Listener, procs) -> None:
    proc = procs.replay(str(bag), "-p", "--wait-for-subscribers", TOPIC)
    _reader(proc)  # drains stderr
    assert published(listener) == 0
    for k in range(2):                                  # paused: one message per play_next
        answer = listener.call(Trigger, "play_next")
        assert answer.success, answer.message
        assert listener.wait_for(k + 1) == list(range(k + 1))
    assert listener.call(Trigger, "is_paused").success
    assert listener.call(SetParameters, "set_rate", rate_request(2.0)).results[0].successful
    assert not listener.call(SetParameters, "set_rate", rate_request(-1.0)).results[0].successful
    assert not listener.call(SetParameters, "set_rate",
                             rate_request("x", ParameterType.PARAMETER_STRING)).results[0].successful
    rate = listener.call(GetParameters, "get_parameters", GetParameters.Request(names=["rate"]))
    assert rate.values[0].double_value == 2.0           # the rate parameter follows set_rate
    listener.call(Empty, "resume")
    assert not listener.call(Trigger, "is_paused").success
    listener.wait_for(6)
    listener.call(Empty, "pause")
    held = published(listener)                          # what was sent before the pause
    assert 6 <= held < N
    assert listener.wait_for(held) == list(range(held))
    assert listener.call(Trigger, "play_next").success
    assert listener.wait_for(held + 1) == list(range(held + 1)), "sent while paused"
    assert published(listener) == held + 1
    listener.call(Empty, "toggle_paused")               # resumes
    assert not listener.call(Trigger, "play_next").success   # only while paused
    assert listener.wait_for(N) == list(range(N))
    listener.spin_while(proc, timeout=20)
    rc, _, text = stop(proc, timeout=10)
    assert rc == 0, text
    assert "Pausing play." in text and "Resuming play." in text and "Set rate to 2" in text
    assert f"published {N} messages" in text


def _controlling_terminal() -> None:
    """In the child: stdin (the pty) becomes the controlling terminal of its new session, so
    the player runs in the terminal's foreground group as it would in a shell."""
    fcntl.ioctl(0, termios.TIOCSCTTY, 0)


def start_on_pty(procs, slave: int, *args: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", *args], stdin=slave,
                            stdout=slave, stderr=subprocess.PIPE, text=True,
                            env=ros_env(), cwd=str(ROOT), start_new_session=True,
                            preexec_fn=_controlling_terminal)
    procs.procs.append(proc)
    return proc


@pytest.mark.slow
@pytest.mark.ros
def test_keyboard_through_a_pty(quick_bag: Path, listener: Listener, procs) -> None:
    master, slave = pty.openpty()
    try:
        proc = start_on_pty(procs, slave, "replay", str(quick_bag), "-p", "--wait-for-subscribers",
                            TOPIC)
        err = _reader(proc)
        log = lambda: "".join(err)   # noqa: E731
        assert wait_until(lambda: "Press SPACE" in log(), 30), log()
        attrs = termios.tcgetattr(slave)
        assert not attrs[3] & termios.ECHO and not attrs[3] & termios.ICANON   # cbreak
        os.write(master, b"\x1b[C")                     # CURSOR_RIGHT: the next message
        assert listener.wait_for(1) == [0], log()
        os.write(master, b"\x1b[A")                     # CURSOR_UP: rate + 0.1
        assert wait_until(lambda: "Set rate to 1.1" in log(), 10), log()
        os.write(master, b"\x1b[B\x1b")                 # CURSOR_DOWN, and half of the next key
        assert wait_until(lambda: "Set rate to 1\n" in log(), 10), log()
        os.write(master, b"[B")
        assert wait_until(lambda: "Set rate to 0.9" in log(), 10), log()
        os.write(master, b"\x1b[C")
        assert listener.wait_for(2) == [0, 1], log()
        os.write(master, b" ")                          # SPACE: resume
        assert listener.wait_for(N) == list(range(N)), log()
        listener.spin_while(proc, timeout=20)
        rc, _, text = stop(proc, timeout=10)
        assert rc == 0, text
        assert "Resuming play." in text
        attrs = termios.tcgetattr(slave)               # the terminal is restored
        assert attrs[3] & termios.ECHO and attrs[3] & termios.ICANON
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.ros
def test_ctrl_c_while_paused_restores_the_terminal(bag: Path, procs) -> None:
    master, slave = pty.openpty()
    try:
        proc = start_on_pty(procs, slave, "replay", str(bag), "-p", "--match-timeout", "0",
                            "--discovery-wait", "0")
        err = _reader(proc)
        assert wait_until(lambda: "Press SPACE" in "".join(err), 30), "".join(err)
        os.write(master, b"\x03")                      # the terminal sends SIGINT
        rc, _, text = stop(proc, 0, timeout=20)
        assert rc == 130, text
        attrs = termios.tcgetattr(slave)
        assert attrs[3] & termios.ECHO and attrs[3] & termios.ICANON
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.ros
def test_no_keyboard_without_a_terminal_or_when_disabled(bag: Path, listener: Listener,
                                                         procs) -> None:
    master, slave = pty.openpty()
    try:
        proc = subprocess.Popen([PYTHON, "-m", "microdubins_ros.cli", "replay", str(bag), "-r",
                                 "20", "--disable-keyboard-controls", "--wait-for-subscribers",
                                 TOPIC], stdin=slave, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=ros_env(), cwd=str(ROOT))
        procs.procs.append(proc)
        listener.spin_while(proc, timeout=30)
        rc, _, text = stop(proc, timeout=10)
        assert rc == 0 and "Press SPACE" not in text, text
        assert listener.got == list(range(N))
    finally:
        os.close(master)
        os.close(slave)


# ---- without ROS: the control on a fake clock, key parsing ------------------------------------

class FakeClock:
    def __init__(self) -> None:
        self.t = 0

    def now(self) -> int:
        return self.t


def test_control_keeps_bag_time_across_pause_and_rate() -> None:
    fake = FakeClock()
    clock = PlaybackClock(origin_ns=1000, now_ns=fake.now)
    control = PlaybackControl(clock)
    clock.start()
    fake.t = 500
    assert control.bag_time_ns() == 1500
    control.pause()
    fake.t = 10_000                                     # paused: bag time stands still
    assert control.bag_time_ns() == 1500
    assert control.set_rate(2.0) and control.bag_time_ns() == 1500
    control.resume()
    fake.t = 10_100
    assert control.bag_time_ns() == 1700                # 100 ns of wall time at rate 2
    assert clock.target_ns(1900) == 10_200
    assert not control.set_rate(0.0) and not control.set_rate(-1) and control.rate == 2.0
    assert not control.play_next()                      # not paused


def test_key_sequences() -> None:
    calls: list[str] = []

    class Fake:
        paused = True
        rate = 1.0

        def toggle_paused(self) -> None:
            calls.append("toggle")

        def play_next(self) -> bool:
            calls.append("next")
            return True

    rates: list[float] = []
    fake = Fake()
    assert handle_keys(b" q\x1b[A", fake, rates.append) == b""   # other keys ignored
    assert handle_keys(b"\x1b[", fake, rates.append) == b"\x1b["  # incomplete: kept
    assert handle_keys(b"\x1b[B", fake, rates.append) == b""
    assert calls == ["toggle"] and rates == [1.1, 0.9]


@pytest.mark.ros
def test_record_space_pauses_and_resumes(tmp_path: Path, procs) -> None:
    """``record`` on a terminal: SPACE toggles pause like ros2 bag record's keyboard."""
    from microdubins_ros.bag.reader import BagReader
    talker = PrivateNode("record_keys_talker")
    master, slave = pty.openpty()
    try:
        pub = talker.node.create_publisher(String, "/ctl/rec", 10)
        written = talker.recorder_written()
        bag = tmp_path / "keys"
        proc = start_on_pty(procs, slave, "record", "-o", str(bag), "--topics", "/ctl/rec",
                            "-p", "50", "--start-paused")
        err = _reader(proc)
        log = lambda: "".join(err)   # noqa: E731
        assert wait_until(lambda: "Press SPACE for pausing/resuming" in log(), 30), log()
        assert talker.spin_until(lambda: pub.get_subscription_count() > 0, 30), log()
        os.write(master, b" ")
        assert wait_until(lambda: "Resuming recording." in log(), 10), log()
        for i in range(10):
            pub.publish(String(data=str(i)))
            talker.spin_until(lambda: False, 0.02)
        # stop once the recorder's status shows the ten written (the bag below is the check)
        talker.spin_until(lambda: written().get("/ctl/rec", 0) >= 10, 30)
        rc, _, text = stop(proc, timeout=20)
        assert rc == 0, text
        with BagReader(bag) as reader:
            assert len(list(reader.messages())) >= 8, text
        attrs = termios.tcgetattr(slave)
        assert attrs[3] & termios.ECHO and attrs[3] & termios.ICANON
    finally:
        talker.close()
        os.close(master)
        os.close(slave)
