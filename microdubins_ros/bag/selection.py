"""Which topics a recorder takes: explicit names, a regex, or all, minus excludes (ros2 bag rules)."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Sequence

from microdubins_ros.bag.errors import BagError


def is_hidden(topic: str) -> bool:
    """A topic is hidden when any of its name tokens starts with an underscore."""
    return any(token.startswith("_") for token in topic.split("/") if token)


def normalize(topic: str) -> str:
    """Absolute topic name ('chatter' -> '/chatter')."""
    topic = topic.strip()
    return topic if topic.startswith("/") else "/" + topic


@dataclass
class TopicSelection:
    """Selection rules; :meth:`wants` answers for one topic name."""

    topics: Sequence[str] = ()
    regex: str = ""
    exclude_regex: str = ""
    exclude_topics: Sequence[str] = ()
    all: bool = False
    include_hidden: bool = False
    always_exclude: Sequence[str] = ()
    _include: re.Pattern[str] | None = field(init=False, default=None)
    _exclude: re.Pattern[str] | None = field(init=False, default=None)

    def __post_init__(self) -> None:
        self.topics = [normalize(t) for t in self.topics if t.strip()]
        self.exclude_topics = {normalize(t) for t in self.exclude_topics if t.strip()}
        try:
            self._include = re.compile(self.regex) if self.regex else None
            self._exclude = re.compile(self.exclude_regex) if self.exclude_regex else None
        except re.error as exc:
            raise BagError(f"bad topic regex: {exc}") from None
        if not (self.all or self.topics or self._include):
            raise BagError("nothing to record: give topics, a regex, or all")

    def wants(self, topic: str) -> bool:
        """True if ``topic`` should be recorded."""
        if topic in self.always_exclude or topic in self.exclude_topics:
            return False
        if self._exclude is not None and self._exclude.search(topic):
            return False
        if topic in self.topics:
            return True
        if is_hidden(topic) and not self.include_hidden:
            return False
        if self.all:
            return True
        return bool(self._include is not None and self._include.search(topic))
