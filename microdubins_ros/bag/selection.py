"""Which topics a recorder (or the player) takes: explicit names, a regex, or all, minus
excludes (ros2 bag rules). Services are recorded through their service event topics
(``<service>/_service_event``): ``services`` / ``all_services`` / ``exclude_services`` select
those, the regexes match the event topic's name; ``topics`` / ``all`` never select them.

With a ``namespace`` (a recorder in ``/lab1``) only the topics inside it are taken, and every
rule reads them by their names at the root (``core/names``): ``/robots/poses`` in ``topics``
means ``/lab1/robots/poses`` and a regex sees ``/robot1/goal`` for ``/lab1/robot1/goal``, so one
config records any one rig."""
from __future__ import annotations

import re
from collections.abc import Collection, Sequence
from dataclasses import dataclass, field

from microdubins_ros.bag.errors import BagError
from microdubins_ros.bag.msgdefs import SERVICE_EVENT_SUFFIX
from microdubins_ros.core.names import check_namespace, strip


def is_hidden(topic: str) -> bool:
    """A topic is hidden when any of its name tokens starts with an underscore."""
    return any(token.startswith("_") for token in topic.split("/") if token)


def service_event_topic(service: str) -> str:
    """The topic rclcpp/rclpy publish a service's events on (introspection enabled)."""
    return normalize(service).rstrip("/") + SERVICE_EVENT_SUFFIX


def is_service_event(topic: str) -> bool:
    """True for a service event topic (``/name/_service_event``)."""
    return topic.endswith(SERVICE_EVENT_SUFFIX)


def normalize(topic: str) -> str:
    """Absolute topic name ('chatter' -> '/chatter')."""
    topic = topic.strip()
    return topic if topic.startswith("/") else "/" + topic


def absolute(name: str) -> str:
    """A bag's topic name made absolute as it is (old rosbag2 bags may store ``chatter``)."""
    return name if name.startswith("/") else "/" + name


@dataclass
class TopicSelection:
    """Selection rules; :meth:`wants` answers for one topic name."""

    topics: Sequence[str] = ()
    regex: str = ""
    exclude_regex: str = ""
    exclude_topics: Collection[str] = ()   # a set after __post_init__
    all: bool = False
    include_hidden: bool = False
    always_exclude: Sequence[str] = ()
    services: Collection[str] = ()   # a set after __post_init__
    all_services: bool = False
    exclude_services: Collection[str] = ()   # a set after __post_init__
    namespace: str = ""   # "" (every topic) or "/lab1": its topics only, read without it
    _include: re.Pattern[str] | None = field(init=False, default=None)
    _exclude: re.Pattern[str] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        try:
            self.namespace = check_namespace(self.namespace)
        except ValueError as exc:
            raise BagError(str(exc)) from None
        self.topics = [normalize(t) for t in self.topics if t.strip()]
        self.exclude_topics = {normalize(t) for t in self.exclude_topics if t.strip()}
        self.services = {service_event_topic(s) for s in self.services if s.strip()}
        self.exclude_services = {service_event_topic(s) for s in self.exclude_services
                                 if s.strip()}
        try:
            self._include = re.compile(self.regex) if self.regex else None
            self._exclude = re.compile(self.exclude_regex) if self.exclude_regex else None
        except re.error as exc:
            raise BagError(f"bad topic regex: {exc}") from None
        if not (self.all or self.topics or self._include or self.services or self.all_services):
            raise BagError("nothing to record: give topics, services, a regex, or all")

    def wants(self, topic: str) -> bool:
        """True if ``topic`` should be recorded."""
        if topic in self.always_exclude:
            return False
        inside = strip(topic, self.namespace)
        if inside is None:
            return False
        topic = inside
        if topic in self.always_exclude or topic in self.exclude_topics:
            return False
        if self._exclude is not None and self._exclude.search(topic):
            return False
        if is_service_event(topic):
            if topic in self.exclude_services:
                return False
            return bool(self.all_services or topic in self.services or topic in self.topics
                        or (self._include is not None and self._include.search(topic)))
        if topic in self.topics:
            return True
        if is_hidden(topic) and not self.include_hidden:
            return False
        if self.all:
            return True
        return bool(self._include is not None and self._include.search(topic))
