"""The ROS graph as the ws-protocol's connection graph (the ``connectionGraph`` capability).

As foxglove_bridge builds it: each topic's publishers and subscribers (either list may be
empty) and each service's providers, named by their nodes' fully qualified names.
``snapshot`` reads the graph (executor thread); the view publishes it when it differs from
the last one, and the SDK sends each subscribed app the difference (``connectionGraphUpdate``),
and the whole graph to one that subscribes.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from foxglove.websocket import ConnectionGraph
from rclpy.node import Node


def _fqn(namespace: str, name: str) -> str:
    return f"{namespace.rstrip('/')}/{name}"


@dataclass(frozen=True)
class GraphSnapshot:
    """Topic -> publisher ids, topic -> subscriber ids, service -> provider ids (sorted tuples)."""

    published: tuple[tuple[str, tuple[str, ...]], ...]
    subscribed: tuple[tuple[str, tuple[str, ...]], ...]
    services: tuple[tuple[str, tuple[str, ...]], ...]

    def graph(self) -> ConnectionGraph:
        out = ConnectionGraph()
        for topic, ids in self.published:
            out.set_published_topic(topic, list(ids))
        for topic, ids in self.subscribed:
            out.set_subscribed_topic(topic, list(ids))
        for service, ids in self.services:
            out.set_advertised_service(service, list(ids))
        return out


def snapshot(node: Node, keep: Callable[[str], bool] = lambda name: True) -> GraphSnapshot:
    """The graph as ``node`` sees it now: the topics and services whose names ``keep`` (a
    namespaced view: its rig's)."""
    published, subscribed = [], []
    for topic, _ in node.get_topic_names_and_types():
        if not keep(topic):
            continue
        pubs = sorted({_fqn(i.node_namespace, i.node_name) for i in node.get_publishers_info_by_topic(topic)})
        subs = sorted({_fqn(i.node_namespace, i.node_name) for i in node.get_subscriptions_info_by_topic(topic)})
        published.append((topic, tuple(pubs)))      # empty too: the app forgets the old ones
        subscribed.append((topic, tuple(subs)))
    providers: dict[str, set[str]] = {}
    for name, namespace in node.get_node_names_and_namespaces():
        try:
            services = node.get_service_names_and_types_by_node(name, namespace)
        except Exception:      # the node left between the two calls
            continue
        for service, _ in services:
            if not keep(service):
                continue
            providers.setdefault(service, set()).add(_fqn(namespace, name))
    return GraphSnapshot(tuple(sorted(published)), tuple(sorted(subscribed)),
                         tuple(sorted((s, tuple(sorted(ids))) for s, ids in providers.items())))
