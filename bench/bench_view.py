"""The view server (``microdubins view``) forwarding the stack to one WebSocket client: drops and CPU.

Run by hand (figures go to docs/benchmarks.md, section "View server"):

    ROS_DOMAIN_ID=58 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_view.py

For each case (10 robots at 30 Hz, 1,000 robots at 10 Hz by default; ``--case N:HZ`` to choose)
the stack runs in real time (the simulator's ``publish_rate`` = HZ, field off), the view server
runs as its own process, and one client here speaks the Foxglove WebSocket protocol (as the
test does), subscribing to every advertised channel, /scene included.  Over ``--seconds`` of
wall time after a warm-up it counts, per stamped topic (/robots/poses, every /<name>/pose,
/clock), the header stamps a ROS subscriber in this process received (what was published) and
those the client received through the view: a stamp seen by ROS but not by the client inside
the common time range is a drop (backlog or otherwise).  CPU is the view process's utime +
stime over the window (/proc/<pid>/stat) / wall time; the client's receive rate in MB/s and
/scene updates per second are reported too.
"""
from __future__ import annotations

import argparse
import json
import re
import struct
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT / "bench"))

from bench_simulator import cpu_seconds  # noqa: E402

from helpers import PYTHON, PrivateNode, Processes, Stack, stack_config, stop, wait_ready, wait_until  # noqa: E402

SUBPROTOCOLS = ["foxglove.websocket.v1", "foxglove.sdk.v1"]
STAMPED = ("geometry_msgs/msg/PoseArray", "geometry_msgs/msg/PoseStamped", "rosgraph_msgs/msg/Clock")


def stamp_of(payload: bytes) -> int:
    """Header stamp [ns] of a CDR PoseArray/PoseStamped or a Clock (first field: a Time)."""
    sec, nsec = struct.unpack_from("<iI", payload, 4)
    return sec * 1_000_000_000 + nsec


def grid(n: int) -> list[tuple[str, float, float, float]]:
    """``n`` robots 3 m apart on a square grid, all at alpha = 0."""
    side = max(1, int(n ** 0.5 + 0.999))
    return [(f"robot{k + 1}", 3.0 * (k % side), 3.0 * (k // side), 0.0) for k in range(n)]


class WsCounter(threading.Thread):
    """The client: subscribes to every channel once advertised, records what arrives.  A
    subscribe answered "Unknown channel ID" is sent again (foxglove-sdk 0.30 sends an
    advertise before it registers the channels: see test_view_server.Client)."""

    def __init__(self, url: str, want: set[str]) -> None:
        super().__init__(daemon=True)
        from websockets.sync.client import connect
        self._connection = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10, max_size=None)
        self.ws = self._connection.__enter__()
        self.want, self.channels, self.subscribed = want, {}, {}
        self.stamps: dict[str, list[int]] = {}
        self.counts: dict[str, int] = {}
        self.bytes = 0
        self.resubscribed = 0
        self.recording = False
        self.stop_flag = threading.Event()

    def run(self) -> None:
        while not self.stop_flag.is_set():
            try:
                frame = self.ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            except Exception:
                return
            if isinstance(frame, str):
                msg = json.loads(frame)
                retry = re.fullmatch(r"Unknown channel ID: (\d+)", msg.get("message", ""))
                if msg["op"] == "status" and retry and int(retry.group(1)) in self.subscribed:
                    self.resubscribed += 1
                    cid = int(retry.group(1))
                    self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": cid, "channelId": cid}]}))
                if msg["op"] == "advertise":
                    new = [c for c in msg["channels"] if c["topic"] not in self.channels]
                    self.channels.update({c["topic"]: c for c in new})
                    subs = [{"id": c["id"], "channelId": c["id"]} for c in new]
                    self.subscribed.update({c["id"]: c for c in new})
                    if subs:
                        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if not self.recording:
                continue
            sub = struct.unpack_from("<I", frame, 1)[0]
            channel = self.subscribed[sub]
            topic, payload = channel["topic"], frame[13:]
            self.bytes += len(frame)
            self.counts[topic] = self.counts.get(topic, 0) + 1
            if channel["schemaName"] in STAMPED:
                self.stamps.setdefault(topic, []).append(stamp_of(payload))

    def close(self) -> None:
        self.stop_flag.set()
        self.join(timeout=5)
        self._connection.__exit__(None, None, None)


def ros_counter(topics: list[str]) -> tuple[PrivateNode, dict[str, list[int]], dict[str, bool]]:
    """A ROS subscriber per stamped topic (the stack's QoS), recording stamps while on."""
    from geometry_msgs.msg import PoseArray, PoseStamped
    from rosgraph_msgs.msg import Clock

    from microdubins_ros.nodes import qos
    node = PrivateNode("bench_view_counter")
    stamps: dict[str, list[int]] = {t: [] for t in topics}
    on = {"recording": False}
    for t in topics:
        cls, profile = (Clock, qos.CLOCK) if t == "/clock" else \
            ((PoseArray, qos.STATE) if t.startswith("/robots/") else (PoseStamped, qos.STATE))
        node.node.create_subscription(cls, t, lambda data, t=t: on["recording"] and stamps[t].append(stamp_of(data)),
                                      profile, raw=True)
    return node, stamps, on


def run_case(n: int, rate: float, seconds: float, warmup: float, workdir: Path) -> dict:
    robots = grid(n)
    config = stack_config(robots, simulator={"real_time_factor": 1.0, "publish_rate": rate})
    per_robot = n <= 100     # the simulator's per_robot_pose_max default
    topics = ["/robots/poses", "/clock"] + ([f"/{r[0]}/pose" for r in robots] if per_robot else [])
    with Stack(config, workdir) as stack, Processes() as procs:
        wait_ready(stack, 60)
        view = procs.start([PYTHON, "-m", "microdubins_ros.cli", "view", "--port", "0"])
        lines: list[str] = []
        threading.Thread(target=lambda: lines.extend(view.stdout), daemon=True).start()
        found = wait_until(lambda: next((m for ln in lines if (m := re.search(r"ws://localhost:(\d+)", ln))), None), 30)
        assert found, f"no URL from the view server: {lines}"
        client = WsCounter(f"ws://127.0.0.1:{found.group(1)}", set(topics))
        client.start()
        node, ros_stamps, on = ros_counter(topics)
        spin = threading.Thread(target=lambda: node.spin_until(lambda: client.stop_flag.is_set(), 3600), daemon=True)
        spin.start()
        assert wait_until(lambda: set(topics) | {"/scene"} <= set(client.channels), 60), sorted(client.channels)
        time.sleep(warmup)                              # subscriptions matched, first scenes drawn
        cpu0, t0 = cpu_seconds(view.pid), time.monotonic()
        client.recording = on["recording"] = True
        time.sleep(seconds)                             # the measurement window
        client.recording = on["recording"] = False
        cpu1, t1 = cpu_seconds(view.pid), time.monotonic()
        time.sleep(0.5)                                 # in-flight frames of the window arrive
        client.close()
        spin.join(timeout=5)
        node.close()
        _, _, err = stop(view, timeout=15)
    published = received = missing = 0
    short: dict[str, tuple[int, int]] = {}
    for t in topics:
        ws, ros = set(client.stamps.get(t, [])), set(ros_stamps[t])
        if not ws or not ros:
            missing += len(ros)
            published += len(ros)
            short[t] = (len(ros), len(ws))
            continue
        lo, hi = max(min(ws), min(ros)), min(max(ws), max(ros))
        pub = {s for s in ros if lo <= s <= hi}
        published += len(pub)
        received += len({s for s in ws if lo <= s <= hi})
        missing += len(pub - ws)
        if pub - ws:
            short[t] = (len(pub), len(pub & ws))
    wall = t1 - t0
    return {"robots": n, "rate": rate, "topics": len(topics), "published": published, "received": received,
            "missing": missing, "cpu": (cpu1 - cpu0) / wall, "mbps": client.bytes / wall / 1e6,
            "scene_hz": client.counts.get("/scene", 0) / wall, "wall": wall,
            "short": short, "resubscribed": client.resubscribed,
            "drop_lines": sum("drop" in ln.lower() or "backlog" in ln.lower() for ln in err.splitlines())}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", action="append", metavar="N:HZ", help="robots:rate (default 10:30 and 1000:10)")
    parser.add_argument("--seconds", type=float, default=10.0, help="measurement window [s] (10)")
    parser.add_argument("--warmup", type=float, default=2.0, help="wait after subscribing [s] (2)")
    args = parser.parse_args()
    cases = [(int(c.split(":")[0]), float(c.split(":")[1])) for c in (args.case or ["10:30", "1000:10"])]
    import tempfile
    print("| robots | rate [Hz] | stamped topics | published | received via view | missing | view CPU / wall "
          "| client MB/s | /scene [Hz] |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for n, rate in cases:
        with tempfile.TemporaryDirectory() as tmp:
            r = run_case(n, rate, args.seconds, args.warmup, Path(tmp))
        print(f"| {r['robots']:,} | {r['rate']:g} | {r['topics']} | {r['published']} | {r['received']} | "
              f"{r['missing']} | {r['cpu']:.3f} | {r['mbps']:.2f} | {r['scene_hz']:.1f} |", flush=True)
        for t, (pub, got) in r["short"].items():
            print(f"  {t}: {got} of {pub} published stamps received", flush=True)
        if r["resubscribed"]:
            print(f"  ({r['resubscribed']} subscribe(s) answered 'Unknown channel ID' were sent again)", flush=True)
        if r["drop_lines"]:
            print(f"  (the view server logged {r['drop_lines']} drop/backlog lines)", flush=True)


if __name__ == "__main__":
    main()
