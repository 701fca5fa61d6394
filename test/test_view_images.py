"""``microdubins view`` forwards the camera's image topics (issue 18, item 5) for Foxglove's Image
panel: /camera/image_raw, /camera/detections_image and ``<topic>/compressed`` as raw CDR channels
with their ros2msg schemas, each capped at ``--image-rate`` frames per second of wall time.

No stack: publishers in this process (30 Hz, a camera's best-effort QoS) and the view as a child.
"""
from __future__ import annotations

import threading
import time
from typing import Any

import pytest
from test_view_server import SUBPROTOCOLS, Client

from helpers import PrivateNode, Processes, microdubins_here, stop

RATE_CAP = 5.0          # --image-rate of the view under test [Hz]
PUBLISH_HZ = 30.0
COUNT_S = 3.0           # wall seconds the forwarded frames are counted over


def _messages() -> dict[str, tuple[Any, str]]:
    """{topic: (message, type name)}: a 640x480 mono8 frame, a small bgr8 overlay, a png."""
    from sensor_msgs.msg import CompressedImage, Image
    raw = Image(height=480, width=640, encoding="mono8", step=640)
    raw.header.frame_id = "camera"
    raw.data = bytes(range(256)) * (640 * 480 // 256)
    overlay = Image(height=120, width=160, encoding="bgr8", step=480)
    overlay.data = bytes(160 * 120 * 3)
    png = CompressedImage(format="png")
    png.data = b"\x89PNG\r\n\x1a\n" + bytes(100)
    return {"/camera/image_raw": (raw, "sensor_msgs/msg/Image"),
            "/camera/detections_image": (overlay, "sensor_msgs/msg/Image"),
            "/camera/image_raw/compressed": (png, "sensor_msgs/msg/CompressedImage")}


@pytest.fixture(scope="module")
def view_with_images():
    """(client factory url, {topic: serialized frame}): the view and 30 Hz image publishers."""
    pytest.importorskip("foxglove")
    from rclpy.qos import qos_profile_sensor_data
    from rclpy.serialization import serialize_message
    node = PrivateNode("image_publishers")
    frames = {}
    pubs = []
    for topic, (msg, _) in _messages().items():
        frames[topic] = serialize_message(msg)
        pubs.append((node.node.create_publisher(type(msg), topic, qos_profile_sensor_data), frames[topic]))
    done = threading.Event()

    def publish() -> None:
        while not done.wait(1.0 / PUBLISH_HZ):
            for pub, data in pubs:
                pub.publish(data)
    thread = threading.Thread(target=publish, daemon=True)
    thread.start()
    try:
        with Processes() as procs:
            proc, url = procs.view("--image-rate", str(RATE_CAP))
            yield url, frames
            status, _, err = stop(proc, timeout=15)
            assert status == 0, f"view exited {status}: {err[-2000:]}"
    finally:
        done.set()
        thread.join(2)
        node.close()


@pytest.mark.ros
@pytest.mark.slow
def test_the_image_topics_are_forwarded_whole_and_rate_capped(view_with_images) -> None:
    websockets_sync = pytest.importorskip("websockets.sync.client")
    from microdubins_ros.bag.msgdefs import message_definition
    url, frames = view_with_images
    types = {topic: name for topic, (_, name) in _messages().items()}
    with websockets_sync.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10, max_size=None) as conn:
        ws = Client(conn)
        assert ws.pump(lambda: set(frames) <= set(ws.channels), 20), sorted(ws.channels)
        for topic, name in types.items():
            channel = ws.channels[topic]
            assert (channel["encoding"], channel["schemaName"], channel["schemaEncoding"]) == ("cdr", name, "ros2msg")
            assert channel["schema"] == message_definition(name).text
        subs = {ws.channels[t]["id"]: k for k, t in enumerate(frames)}
        ws.subscribe(subs)
        assert ws.pump(lambda: all(ws.messages.get(k) for k in subs.values()), 20), ws.statuses
        start = time.monotonic()
        counted = {k: len(ws.messages[k]) for k in subs.values()}
        ws.pump(lambda: time.monotonic() - start > COUNT_S, COUNT_S + 5)
        elapsed = time.monotonic() - start
    for k, topic in enumerate(frames):
        got = ws.messages[k]
        assert all(payload == frames[topic] for _, payload in got), topic   # whole frames, unchanged
        n = len(got) - counted[k]
        print(f"{topic}: {n} frames in {elapsed:.1f} s (published at {PUBLISH_HZ:g} Hz, cap {RATE_CAP:g} Hz)")
        assert 1 <= n <= RATE_CAP * elapsed + 2, (topic, n, elapsed)
    assert len(frames["/camera/image_raw"]) > 640 * 480


@pytest.mark.parametrize("value", ["-1", "nan", "fast", "2000"])
def test_a_bad_image_rate_is_one_line(value: str) -> None:
    out = microdubins_here("view", "--image-rate", value)
    assert out.returncode == 2 and "--image-rate" in out.stderr and "Traceback" not in out.stderr, out.stderr
