"""Two stacks side by side on one domain, in /lab1 and /lab2 (issue 22, item 1).

/lab1 is named by the config's ``launch.namespace``, /lab2 by ``microdubins launch --namespace``.
Each keeps its parameter blocks, its own clock and diagnostics, serves its own goals; a
recorder in /lab1 records /lab1 only, and its bag replays into a third namespace.
"""
from __future__ import annotations

import json
import signal
import struct
import time

import pytest

from helpers import (
    PYTHON,
    PrivateNode,
    Processes,
    Stack,
    microdubins,
    microdubins_many,
    stack_config,
    stop,
    wait_started,
)

pytestmark = [pytest.mark.ros, pytest.mark.slow]

LAB1, LAB2 = "/lab1", "/lab2"
#: (start x, y, alpha) and goal of each rig: different, so a pose or goal that crossed over shows.
START = {LAB1: (0.0, 0.0, 0.0), LAB2: (1.0, -1.0, 0.0)}
GOAL = {LAB1: (4.0, 4.0), LAB2: (3.0, 2.0)}


@pytest.fixture(scope="module")
def rigs(tmp_path_factory):
    """Both stacks up, a StackClient in each namespace and a listener at the root."""
    from microdubins_ros.nodes.client import StackClient
    work = tmp_path_factory.mktemp("ns")
    cfg1 = stack_config([("robot1", *START[LAB1])])
    cfg1["launch"]["namespace"] = LAB1
    cfg2 = stack_config([("robot1", *START[LAB2])])
    (work / "a").mkdir()
    (work / "b").mkdir()
    with Stack(cfg1, work / "a") as s1, Stack(cfg2, work / "b", launch_args=["--namespace", LAB2]) as s2:
        wait_started(s1)
        wait_started(s2)
        with StackClient("ns_test_1", namespace=LAB1) as c1, StackClient("ns_test_2", namespace=LAB2) as c2:
            assert c1.wait_ready(40), s1.log()
            assert c2.wait_ready(40), s2.log()
            listener = PrivateNode("ns_listener")
            try:
                yield {LAB1: s1, LAB2: s2}, {LAB1: c1, LAB2: c2}, listener, work
            finally:
                listener.close()


def test_each_stack_has_its_parameter_blocks_and_its_own_names(rigs):
    stacks, _, listener, _ = rigs
    r1, r2, u1 = microdubins_many(["param", "get", "simulator", "real_time_factor", "--namespace", LAB1],
                                  ["param", "get", "planner", "command_lead_time", "--namespace", LAB2],
                                  ["param", "get", "planner", "use_sim_time", "--namespace", LAB1])
    assert r1.returncode == 0 and "20.0" in r1.stdout, (r1, stacks[LAB1].log()[-2000:])
    assert r2.returncode == 0 and "1.0" in r2.stdout, r2
    assert u1.returncode == 0 and "True" in u1.stdout, u1
    nodes, topics, pose = microdubins_many(["node", "list", "--namespace", LAB1, "--wait", "8"],
                                           ["topics", "--namespace", LAB2, "--wait", "8"],
                                           ["echo", "robots/poses", "--once", "--namespace", LAB2])
    assert nodes.returncode == 0 and "/lab1/planner" in nodes.stdout and "/lab2/" not in nodes.stdout, nodes
    assert topics.returncode == 0 and "/lab2/robots/poses" in topics.stdout and "/lab1/" not in topics.stdout, topics
    assert pose.returncode == 0 and "poses:" in pose.stdout, pose
    node = listener.node

    def graph_settled() -> bool:
        return all(node.count_publishers(f"{ns}/{t}") >= 1 for ns in (LAB1, LAB2)
                   for t in ("clock", "diagnostics", "field", "robots/poses"))
    assert listener.spin_until(graph_settled, 20.0), node.get_topic_names_and_types()
    for ns in (LAB1, LAB2):
        for topic in ("clock", "field", "robots/poses", "diagnostics"):
            owners = {info.node_namespace for info in node.get_publishers_info_by_topic(f"{ns}/{topic}")}
            assert owners <= {ns}, (topic, owners)   # (a client of the test may publish too: its own ns)
        sims = [i.node_namespace for i in node.get_subscriptions_info_by_topic(f"{ns}/field")]
        assert sims == [ns], sims
    for root in ("/clock", "/field", "/robots/poses", "/diagnostics", "/goal_pose"):
        assert node.count_publishers(root) == 0 and node.count_subscribers(root) == 0, root


def test_goals_in_both_namespaces_are_served_by_their_own_planner_and_recorded_per_rig(rigs):
    stacks, clients, listener, work = rigs
    bag = work / "lab1_bag"
    with Processes() as procs:
        rec = procs.start([PYTHON, "-m", "microdubins_ros.cli", "record", "-a", "-o", str(bag),
                           "--namespace", LAB1])
        written = listener.recorder_written("lab1/recorder")
        assert listener.spin_until(lambda: f"{LAB1}/robots/poses" in written(), 30.0), written()
        g1, g2 = microdubins_many(*(["goal", *map(str, GOAL[ns]), "--wait", "--timeout", "60", "--namespace", ns]
                                    for ns in (LAB1, LAB2)), timeout=90)
        # the recorder has written the goal (a SIGINT the moment the tools exit could beat its
        # write on a loaded machine); a goal it never got fails here
        assert listener.spin_until(lambda: written().get(f"{LAB1}/goal_pose", 0) >= 1, 15.0), \
            (written(), g1.stderr[-2000:])
        stop(rec, signal.SIGINT)
    verdicts = {}
    for ns, r in ((LAB1, g1), (LAB2, g2)):
        assert r.returncode == 0, (r, stacks[ns].log()[-3000:])
        verdicts[ns] = v = json.loads(r.stdout)
        assert v["state"] == "arrived" and float(v["final_error"]) < 1e-6, v
        assert (float(v["goal_x"]), float(v["goal_y"])) == GOAL[ns], v
    for ns, other in ((LAB1, LAB2), (LAB2, LAB1)):
        client = clients[ns]
        seen = {d.get("goal_id") for d in client.diagnostics}
        assert verdicts[ns]["goal_id"] in seen and verdicts[other]["goal_id"] not in seen, (ns, seen)
        assert client.wait_for(lambda c=client, ns=ns: c.poses is not None and abs(c.poses.xy[0][0] - GOAL[ns][0])
                               + abs(c.poses.xy[0][1] - GOAL[ns][1]) < 1e-5, 10.0), (ns, client.poses)

    from microdubins_ros.bag.reader import BagReader
    from microdubins_ros.bag.trajectory import load_run
    with BagReader(bag) as reader:
        topics = set(reader.topics)
        assert all(t.startswith(LAB1 + "/") for t in topics), topics
        assert {f"{LAB1}/robots/poses", f"{LAB1}/field", f"{LAB1}/clock", f"{LAB1}/diagnostics",
                f"{LAB1}/goal_pose"} <= topics, topics
        run = load_run(reader)             # a namespaced bag plots as a root one
        assert run.paths and (run.goals[0][1], run.goals[0][2]) == GOAL[LAB1], run.goals

    from geometry_msgs.msg import PoseArray

    from microdubins_ros.nodes import qos
    got: list[PoseArray] = []
    listener.node.create_subscription(PoseArray, "/lab3/robots/poses", got.append, qos.STATE)
    with Processes() as procs:   # /lab3 has no stack: the guard lets the stack inputs through
        rep = procs.replay(str(bag), "--namespace", "/lab3", "--topics", f"{LAB1}/robots/poses",
                           "--disable-keyboard-controls", "--discovery-wait", "1")
        assert listener.spin_until(lambda: got, 30.0), rep.poll()
        stop(rep, signal.SIGINT)
    # Without --namespace the /lab1 bag goes back to /lab1, whose simulator is live: the guard
    # keeps its field commands and goals from being replayed into that rig.
    guarded = microdubins("replay", str(bag), "--topics", f"{LAB1}/field", f"{LAB1}/goal_pose",
                          "--disable-keyboard-controls", "--discovery-wait", "8", timeout=120)
    skips = [line for line in guarded.stderr.splitlines() if line.startswith("replay: not replaying")]
    assert guarded.returncode == 0 and len(skips) == 1, guarded
    # (the guard names the first live stack node the graph lists: /lab1's simulator or planner)
    assert f"{LAB1}/field" in skips[0] and any(f"node {LAB1}/{n} is running" in skips[0]
                                               for n in ("simulator", "planner")), skips


def test_a_view_in_a_namespace_offers_its_rig_only_and_sends_the_apps_goal_to_it(rigs, tmp_path):
    """``microdubins view --namespace /lab1``: /lab1's topics and services only (no /lab2/reset
    for a stray click), and a goal from the app reaches /lab1's planner, not /lab2's."""
    pytest.importorskip("foxglove")
    websockets_sync = pytest.importorskip("websockets.sync.client")

    from test_view_connection import SUBPROTOCOLS, Client

    _, clients, _, _ = rigs
    with Processes() as procs:
        proc, url = procs.view("--namespace", LAB1)
        with websockets_sync.connect(url, subprotocols=SUBPROTOCOLS, open_timeout=10,
                                     max_size=None, max_queue=None) as conn:
            ws = Client(conn)
            assert ws.pump(lambda: f"{LAB1}/reset" in ws.services and f"{LAB1}/robots/poses" in ws.channels, 30), \
                (sorted(ws.services), sorted(ws.channels))
            assert not [n for n in ws.services if not n.startswith(LAB1 + "/")], sorted(ws.services)
            assert not [t for t in ws.channels if not t.startswith(LAB1 + "/") and t != "/scene"], \
                sorted(ws.channels)                     # (/scene: the view's own drawing)
            ws.send({"op": "advertise", "channels": [{"id": 3, "topic": "/clicked_point", "encoding": "json",
                                                      "schemaName": "geometry_msgs/PointStamped"}]})
            point = {"header": {"stamp": {"sec": 2001, "nsec": 0}, "frame_id": "map"},
                     "point": {"x": 1.0, "y": 2.0, "z": 0.0}}
            ws.ws.send(struct.pack("<BI", 0x01, 3) + json.dumps(point).encode())
            states = ("planning", "executing", "arrived", "failed")
            heard = ws.pump(lambda: clients[LAB1].verdict("2001.000000000", 0.05, states), 40)
            assert heard, (ws.statuses[-3:], clients[LAB1].diagnostics[-3:])
            verdict = clients[LAB1].verdict("2001.000000000", 60)
            assert verdict is not None and verdict["state"] == "arrived", verdict
            assert "2001.000000000" not in {d.get("goal_id") for d in clients[LAB2].diagnostics}
        status, _, err = stop(proc, timeout=15)
        assert status == 0 and "Traceback" not in err, err[-3000:]


def test_each_rig_has_its_own_clock(rigs):
    from rosgraph_msgs.msg import Clock
    from std_srvs.srv import SetBool

    from microdubins_ros.nodes import qos
    _, clients, listener, _ = rigs
    latest: dict[str, int] = {}
    for ns in (LAB1, LAB2):
        listener.node.create_subscription(
            Clock, f"{ns}/clock", lambda m, ns=ns: latest.__setitem__(ns, m.clock.sec * 10**9 + m.clock.nanosec),
            qos.CLOCK)
    assert listener.spin_until(lambda: len(latest) == 2, 20.0)
    assert clients[LAB1].call("/pause", SetBool, data=True).success
    try:
        # what was sent before the pause has arrived: LAB1's clock unchanged for 0.5 s
        seen = {"at": latest[LAB1], "since": time.monotonic()}

        def quiet() -> bool:
            if latest[LAB1] != seen["at"]:
                seen.update(at=latest[LAB1], since=time.monotonic())
            return time.monotonic() - seen["since"] > 0.5
        assert listener.spin_until(quiet, 10.0), latest
        paused_at, other_at = latest[LAB1], latest[LAB2]
        assert listener.spin_until(lambda: latest[LAB2] - other_at > 2 * 10**9, 20.0), latest
        assert latest[LAB1] == paused_at, (latest, paused_at)
    finally:
        assert clients[LAB1].call("/pause", SetBool, data=False).success
    t = latest[LAB1]
    assert listener.spin_until(lambda: latest[LAB1] > t, 10.0)


def test_bad_namespace_is_one_line_exit_2():
    r = microdubins("launch", "--namespace", "/9lab")
    assert r.returncode == 2 and "not a ROS namespace" in r.stderr and "Traceback" not in r.stderr, r
