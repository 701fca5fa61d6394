"""The stack's inputs: every topic that commands the robots or feeds the planner, in one place.

The replay's command guard (``nodes/player.py``) keeps a bag from publishing on any of them
while a stack is live; ``test/test_stack_inputs.py`` checks this list against what the
simulator, planner, tracker bridge and field driver really subscribe to and serve.
"""
from __future__ import annotations

import re

from .names import strip

#: Topics the stack's nodes subscribe to (with their default names): the field command and
#: the applied field, goals of every kind, poses, detections, q/m estimates and the sim clock.
INPUT_TOPICS = (
    "/field",                            # simulator, field_driver: the coil command
    "/field/applied",                    # tracker_bridge: field changes as applied
    "/goal_pose", "/clicked_point",      # planner: RViz goals
    "/move_base_simple/goal",            # the older RViz goal topic (a planner goal_topic)
    "/robots/goals",                     # planner: fleet goals
    "/robots/poses", "/robots/poses_at_events",        # planner: the robots' states
    "/camera/detections",                # tracker_bridge: camera detections
    "/robots/charge_to_mass_estimate",   # planner: q/m estimates
    "/clock",                            # every node with use_sim_time
    "/diagnostics",                      # planner: the simulator's contacts with the arena
)
#: Per-robot inputs (``/<name>/goal``).
INPUT_PATTERNS = (re.compile(r"/[^/]+/goal"),)
#: Services that change what the stack does; their recorded events are guarded too.
INPUT_SERVICES = ("/cancel", "/rendezvous", "/reset", "/pause")
#: Names of the stack's nodes: one of them on the graph means a live stack; their own services
#: (``/<node>/...``: parameters, the field driver's lifecycle) count as inputs as well.
STACK_NODES = ("simulator", "planner", "field_driver", "tracker_bridge")
#: Nodes that turn sensor data into a stack input (the camera detector: images -> detections).
#: On the graph they make a stack live too, but what they subscribe to (``/camera/image_raw``)
#: is sensor data, replayed into them: that is how a lab develops a detector on recorded data.
SENSOR_NODES = ("camera_detector",)
#: Every node that makes a stack live; a bag topic that one of them publishes live (e.g.
#: ``/camera/detections`` of a live detector, ``/camera/image_raw`` of a rendering simulator)
#: is not replayed either: two sources on one topic would interleave.
LIVE_NODES = STACK_NODES + SENSOR_NODES
#: A node that *applies* field commands: it subscribes to :data:`COMMAND_TOPIC` and publishes
#: :data:`APPLIED_TOPIC` (what it applied, as the simulator and the field driver do). Such a node
#: makes a stack live whatever its name: how a lab's own coil driver declares itself. A plain
#: /field listener (``microdubins echo /field``, a plotter) applies nothing and does not.
COMMAND_TOPIC = "/field"
APPLIED_TOPIC = "/field/applied"
#: Topics every node publishes: never counted as a live node's product.
INFRASTRUCTURE_TOPICS = ("/rosout", "/parameter_events")
SERVICE_EVENT_SUFFIX = "/_service_event"


def is_stack_input(topic: str, namespace: str = "") -> bool:
    """True for a topic (absolute name) that commands or feeds the stack: :data:`INPUT_TOPICS`,
    :data:`INPUT_PATTERNS`, or the service events of :data:`INPUT_SERVICES` and of the stack
    nodes' own services.  These are the names of a stack at the root: in ``namespace`` (a
    stack in ``/lab1``) the topic is read without it, and a topic outside it is not this
    stack's input (``core/names.strip``)."""
    inside = strip(topic, namespace)
    if inside is None:
        return False
    topic = inside
    if topic in INPUT_TOPICS or any(p.fullmatch(topic) for p in INPUT_PATTERNS):
        return True
    if topic.endswith(SERVICE_EVENT_SUFFIX):
        service = topic[:-len(SERVICE_EVENT_SUFFIX)]
        return service in INPUT_SERVICES or any(service.startswith(f"/{node}/") for node in LIVE_NODES)
    return False
