"""Large raw camera frames over DDS on loopback: how many arrive (issue 18, docs/rig.md).

A publisher process sends FRAMES mono8 ``sensor_msgs/Image`` frames at RATE Hz to a subscriber
in this process, both best effort (a camera driver's sensor-data QoS) or both reliable, over
Fast DDS's default transports (shared memory between local processes) or UDPv4 only (as between
two hosts, or containers without a shared /dev/shm: a 4 MB frame is ~65 fragments of 64 kB, and
best effort loses the whole frame with any one of them), the launcher's loopback profile
(``microdubins_ros/config/fastdds_loopback.xml``), and that profile as it was before issue 18
(user data over UDP 127.0.0.1, Fast DDS's default 512 kB shared-memory segment, which does not
hold a 4 MB frame).  Prints one line per case.

    ROS_DOMAIN_ID=41 python bench/bench_image_transport.py [--frames 150] [--rate 30] [--only N ...]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

SIZES = ((640, 480), (2048, 2048))
TOPIC = "/bench/image_raw"


def _qos(reliable: bool):
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)


def publish(width: int, height: int, frames: int, rate: float, reliable: bool) -> None:
    """The child: wait for the subscriber, then ``frames`` frames at ``rate`` Hz."""
    import rclpy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import Image
    rclpy.init()
    node = rclpy.create_node("bench_image_publisher")
    pub = node.create_publisher(Image, TOPIC, _qos(reliable))
    msg = Image(width=width, height=height, encoding="mono8", step=width)
    msg.data = bytes(width * height)
    data = serialize_message(msg)
    deadline = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(1.0)                       # the subscriber's side matches too
    start = time.monotonic()
    for k in range(frames):
        time.sleep(max(0.0, start + k / rate - time.monotonic()))
        pub.publish(data)
    time.sleep(1.0)                       # reliable: let the last ones be delivered
    node.destroy_node()
    rclpy.shutdown()


def measure(width: int, height: int, frames: int, rate: float, reliable: bool, extra: dict[str, str]) -> int:
    """Frames the subscriber here received of ``frames`` sent, with the variables ``extra`` set."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import Image
    saved = {k: os.environ.get(k) for k in extra}
    os.environ.update(extra)              # this process's participant too (read at its creation)
    env = dict(os.environ)
    context = Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_image_subscriber", context=context)
    got = [0]
    node.create_subscription(Image, TOPIC, lambda _m: got.__setitem__(0, got[0] + 1), _qos(reliable), raw=True)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    child = subprocess.Popen([sys.executable, __file__, "--publish", str(width), str(height), str(frames),
                              str(rate), "1" if reliable else "0"], env=env)
    try:
        while child.poll() is None:
            executor.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return got[0]


#: What the loopback profile had before shared memory carried user data (for the comparison).
UDP_DEFAULT_LOCATORS = """      <defaultUnicastLocatorList>
        <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
      </defaultUnicastLocatorList>
"""


def cases() -> list[tuple[str, dict[str, str]]]:
    """(label, variables): Fast DDS's defaults, UDPv4 only, the launcher's loopback profile
    (``core/transport``), and that profile as it was: UDP 127.0.0.1 as the default unicast
    locator (user data over UDP) and the default 512 kB shared-memory segment."""
    import re
    import tempfile

    from microdubins_ros.core.transport import PROFILE_FILE, RANGE, loopback_profile
    profile = loopback_profile()
    assert profile is not None
    text = re.sub(r"\s*<segment_size>\d+</segment_size>", "", profile.read_text())
    text = text.replace("      <builtin>", UDP_DEFAULT_LOCATORS + "      <builtin>", 1)
    old = os.path.join(tempfile.mkdtemp(), "fastdds_loopback_udp.xml")
    with open(old, "w", encoding="utf-8") as f:
        f.write(text)
    return [("default", {}), ("UDPv4 only", {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}),
            ("loopback profile", {PROFILE_FILE: str(profile), RANGE: "SYSTEM_DEFAULT"}),
            ("profile, UDP user data", {PROFILE_FILE: old, RANGE: "SYSTEM_DEFAULT"})]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--only", nargs="*", default=None, metavar="N",
                        help="run only these cases (0-based: default, UDPv4 only, loopback profile, "
                             "the profile with UDP user data)")
    parser.add_argument("--publish", nargs=5, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        w, h, n, r, rel = args.publish
        publish(int(w), int(h), int(n), float(r), rel == "1")
        return
    for k, (label, extra) in enumerate(cases()):
        if args.only is not None and str(k) not in args.only:
            continue
        for width, height in SIZES:
            for reliable in (False, True):
                t0 = time.monotonic()
                got = measure(width, height, args.frames, args.rate, reliable, extra)
                print(f"{label:22s} {width}x{height} mono8 "
                      f"{'reliable   ' if reliable else 'best effort'} {args.rate:g} Hz: "
                      f"{got}/{args.frames} frames received ({time.monotonic() - t0:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
