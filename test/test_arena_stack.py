"""The arena in a running stack (issue 19): the simulator stops a robot at an obstacle and says so
on /diagnostics, the planner fails the goal with that contact, and publishes its own arena on /map
(latched, as map_server does); a goal on an obstacle fails before planning."""
from __future__ import annotations

import math
import threading

import pytest
import yaml

from helpers import ready_stack, stack_config, wait_until

pytestmark = [pytest.mark.ros, pytest.mark.slow]

#: A wall the simulator knows and the planner does not: x in [2.0, 2.4] across the robot's circle.
WALL = {"obstacles": [{"polygon": [[2.0, -3.0], [2.4, -3.0], [2.4, 3.0], [2.0, 3.0]]}]}
#: The planner's arena: one pillar, far from the robot's way.
PILLAR = {"obstacles": [{"circle": {"center": [-5.0, -5.0], "radius": 0.5}}]}


@pytest.fixture(scope="module")
def arena_stack(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("arena")
    (tmp / "wall.yaml").write_text(yaml.safe_dump(WALL))
    (tmp / "pillar.yaml").write_text(yaml.safe_dump(PILLAR))
    cfg = stack_config([("robot1", 0.0, 0.0, 0.0)], robot_body_radius=[0.1],
                       simulator={"arena_file": str(tmp / "wall.yaml")},
                       planner={"arena_file": str(tmp / "pillar.yaml"), "closed_loop": False})
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import OccupancyGrid

    from microdubins_ros.nodes import qos
    contacts: list[dict[str, str]] = []
    lock = threading.Lock()

    def on_diag(msg) -> None:
        with lock:
            contacts.extend({kv.key: kv.value for kv in st.values} | {"message": st.message}
                            for st in msg.status if st.name == "microdubins/simulator/contact")
    with ready_stack(cfg, tmp, "arena_client") as (stack, client):
        client.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.DIAGNOSTICS)
        maps: list[OccupancyGrid] = []
        client.node.create_subscription(OccupancyGrid, "/map", maps.append, qos.MAP)  # subscribed late: latched
        yield stack, client, contacts, maps


def test_a_robot_stops_at_the_wall_the_simulator_reports_it_and_the_goal_fails_with_it(arena_stack):
    stack, client, contacts, _ = arena_stack
    gid = client.send_goal(3.5, 0.5, robot="robot1")  # beyond the wall: the planner plans through it
    verdict = client.verdict(gid, 60.0)
    assert verdict is not None and verdict["state"] == "failed", (verdict, stack.log()[-3000:])
    assert "robot1 touched obstacle 1 (polygon) at t = " in verdict.get("reason", ""), verdict
    assert wait_until(lambda: contacts, 10), stack.log()[-3000:]
    c = contacts[0]
    assert c["robot"] == "robot1" and c["obstacle"] == "obstacle 1 (polygon)"
    assert float(c["x"]) == pytest.approx(1.9, abs=1e-6)  # the disc's edge on the wall at x = 2.0
    assert "touched obstacle 1 (polygon)" in stack.log() and "Traceback" not in stack.log()
    x, y = client.poses.xy[0]
    assert x <= 1.9 + 1e-6 and math.isfinite(y)  # it never passed


def test_the_planner_publishes_its_arena_on_map_latched(arena_stack):
    _, client, _, maps = arena_stack
    assert client.wait_for(lambda: maps, 10)
    m = maps[-1]
    assert m.header.frame_id == "map" and m.info.resolution == pytest.approx(0.05)
    assert (m.info.width, m.info.height) == (20, 20)
    assert (m.info.origin.position.x, m.info.origin.position.y) == pytest.approx((-5.5, -5.5))
    occupied = sum(1 for v in m.data if v == 100)
    assert math.pi * 10 ** 2 <= occupied <= 20 * 20  # a conservative cover of the disc: every point inside
    assert set(m.data) <= {0, 100}


def test_a_goal_on_an_obstacle_fails_before_planning_with_the_reason(arena_stack):
    stack, client, _, _ = arena_stack
    gid = client.send_goal(-5.2, -5.0, robot="robot1")
    verdict = client.verdict(gid, 30.0)
    assert verdict is not None and verdict["state"] == "failed", (verdict, stack.log()[-3000:])
    assert "obstacle 1 (circle)" in verdict.get("reason", ""), verdict
