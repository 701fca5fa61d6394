"""A flood of goals (issue 23 item 5): N goals as fast as one publisher goes on /robot1/goal into a
running stack; how many goal ids got a final verdict (and how many more than one), and how many
/diagnostics messages and statuses the planner published meanwhile (docs/robustness.md).

    timeout 300 .venv/bin/python bench/bench_goal_flood.py 1000
"""
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))
os.environ.setdefault("ROS_DOMAIN_ID", os.environ.get("MICRODUBINS_TEST_DOMAIN", "50"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402

from helpers import Stack, stack_config, wait_ready  # noqa: E402
from microdubins_ros.core.goal_record import TERMINAL_STATES  # noqa: E402
from microdubins_ros.core.units import NS_PER_S  # noqa: E402
from microdubins_ros.nodes import qos  # noqa: E402
from microdubins_ros.nodes.client import StackClient  # noqa: E402

n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
with tempfile.TemporaryDirectory() as tmp, Stack(stack_config(simulator={"real_time_factor": 5.0}), Path(tmp)) as st:
    wait_ready(st)
    with StackClient("flood") as c:
        assert c.wait_ready(30)
        msgs = []
        c.node.create_subscription(DiagnosticArray, "/diagnostics", msgs.append, qos.DIAGNOSTICS)
        pub = c.node.create_publisher(PointStamped, "/robot1/goal",
                                      QoSProfile(depth=n, reliability=ReliabilityPolicy.RELIABLE))
        while pub.get_subscription_count() == 0:
            time.sleep(0.02)
        time.sleep(1.0)
        x, y = c.poses.xy[0]
        m0, ids, t0 = len(msgs), [], time.monotonic()
        for k in range(n):
            msg = PointStamped()
            msg.header.frame_id = "map"
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(c._stamp(), NS_PER_S)
            msg.point.x, msg.point.y = float(x) + 1.5 + 0.001 * k, float(y) + 1.0
            pub.publish(msg)
            ids.append(f"{msg.header.stamp.sec}.{msg.header.stamp.nanosec:09d}")
        sent = time.monotonic() - t0
        c.wait_delivered(pub, 10.0)
        last = c.verdict(ids[-1], 60)
        time.sleep(2.0)  # the 1 Hz status carries any verdict still pending
        statuses = [{kv.key: kv.value for kv in s.values} for m in msgs[m0:] for s in m.status]
        idset = set(ids)
        # the 1 Hz status repeats the current one unchanged: count it once
        distinct: dict[str, set[tuple[tuple[str, str], ...]]] = {}
        for s in statuses:
            if s.get("state") in TERMINAL_STATES and s.get("goal_id") in idset:
                distinct.setdefault(s["goal_id"], set()).add(tuple(sorted(s.items())))
        finals = {gid: len(v) for gid, v in distinct.items()}
        states: dict[str, int] = {}
        for v in distinct.values():
            for items in v:
                state = dict(items)["state"]
                states[state] = states.get(state, 0) + 1
        print(f"{n} goals sent in {sent:.3f} s; last goal: {last and last['state']}; goal ids with a final "
              f"verdict: {len(finals)}, with more than one distinct: {sum(v > 1 for v in finals.values())}; "
              f"final verdicts by state: {states}; /diagnostics messages: {len(msgs) - m0}, statuses: "
              f"{len(statuses)}")
