"""A background spin survives a failing callback (a client that went deaf after one exception
never heard a verdict again) and ends at shutdown."""
from __future__ import annotations

import io

import pytest

from helpers import PrivateNode, wait_until
from microdubins_ros.nodes.spinning import spin_thread, spin_while

pytestmark = pytest.mark.ros


def test_a_raising_callback_is_reported_once_and_the_thread_spins_on() -> None:
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    private = PrivateNode("spinning_probe")
    got: list[str] = []

    def on_message(msg: String) -> None:
        if msg.data.startswith("bad"):
            raise ValueError(f"cannot use {msg.data}")
        got.append(msg.data)
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    node = private.node
    node.create_subscription(String, "/spinning_probe", on_message, qos)
    pub = node.create_publisher(String, "/spinning_probe", qos)
    try:
        thread = spin_thread(private.executor, private.context.ok, 0.01, "probe")   # reports: stderr
        assert wait_until(lambda: pub.get_subscription_count() > 0, 10)
        for text in ("bad", "bad", "good"):
            pub.publish(String(data=text))
        assert wait_until(lambda: got == ["good"], 10), got
        assert thread.is_alive()
    finally:
        private.context.try_shutdown()
    thread.join(5)
    assert not thread.is_alive()    # shutdown ends it


def test_reports_name_the_spinner_and_the_error_once() -> None:
    class Failing:
        def __init__(self) -> None:
            self.calls = 0

        def spin_once(self, timeout_sec: float) -> None:
            self.calls += 1
            raise RuntimeError("wait set index too big")
    executor, out = Failing(), io.StringIO()
    spin_while(executor, lambda: executor.calls < 5, 0.0, "probe", out)
    assert executor.calls == 5
    text = out.getvalue()
    assert text.count("probe: a callback raised RuntimeError: wait set index too big (spinning on)") == 1, text
