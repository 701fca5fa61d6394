"""One way to read a YAML file given by a user: a one-line error naming the file, never a traceback.

The launcher's config, the fleet problem, the recorder's storage config and QoS overrides all
come from files a user writes; each caller raises its own error type (ConfigError, BagError,
ValueError) so that its command exits 2 with the line.  The files may be hostile, so aliases
(``*name``: a 400-byte "billion laughs" file grows to gigabytes once walked), files above
``MAX_BYTES``, nesting deeper than ``MAX_DEPTH`` and, given a ``deadline``, parses that outlast it
are refused.  ROS-free.
"""
from __future__ import annotations

import os
import time
from typing import TYPE_CHECKING, Any

import yaml
from yaml.composer import Composer
from yaml.constructor import SafeConstructor
from yaml.events import AliasEvent, Event, MappingStartEvent, SequenceStartEvent
from yaml.nodes import Node
from yaml.resolver import Resolver

#: Largest file read [bytes]: a 1,000-robot fleet problem is about 105 kB, a launch config a few kB.
MAX_BYTES = 1 << 20
#: Deepest nesting of mappings and lists (every file of the stack needs fewer than 10 levels).
MAX_DEPTH = 64

try:  # libyaml scans and parses (about 6x faster than pure Python); composing stays in Python
    from yaml._yaml import CParser as _Parser
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    from yaml.parser import Parser
    from yaml.reader import Reader
    from yaml.scanner import Scanner

    class _Parser(Reader, Scanner, Parser):  # type: ignore[no-redef]
        """The pure-Python reader, scanner and parser as one class (CParser's shape)."""

        def __init__(self, stream: str) -> None:
            Reader.__init__(self, stream)
            Scanner.__init__(self)
            Parser.__init__(self)


class YamlRefused(ValueError):
    """The text uses a YAML feature the stack refuses, or its parse outlasted the deadline."""


class _Composer(Composer):
    """Composer that refuses alias events, nesting deeper than ``MAX_DEPTH`` and a passed deadline."""

    deadline: float = float("inf")
    depth: int = 0
    if TYPE_CHECKING:  # the parser's, mixed in by SafeLoader
        def check_event(self, *choices: type[Event]) -> bool: ...
        def peek_event(self) -> Event: ...

    def _where(self) -> str:
        """"line L, column C" of the next event."""
        mark = self.peek_event().start_mark
        return "" if mark is None else f"line {mark.line + 1}, column {mark.column + 1}"

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        if self.check_event(AliasEvent):
            raise YamlRefused(f"YAML aliases (*name) are not allowed ({self._where()})")
        if time.monotonic() > self.deadline:
            raise YamlRefused("not read within the time limit")
        if self.check_event(SequenceStartEvent, MappingStartEvent):  # (CParser: exact classes)
            self.depth += 1
            if self.depth > MAX_DEPTH:
                raise YamlRefused(f"nested deeper than {MAX_DEPTH} levels ({self._where()})")
            try:
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1
        return super().compose_node(parent, index)


class SafeLoader(_Parser, _Composer, SafeConstructor, Resolver):  # type: ignore[misc]
    """``yaml.SafeLoader`` without aliases, with a depth limit and an optional deadline."""

    def __init__(self, stream: str, deadline: float = float("inf")) -> None:
        _Parser.__init__(self, stream)
        _Composer.__init__(self)
        SafeConstructor.__init__(self)
        Resolver.__init__(self)
        self.deadline = deadline

    # the C parser also composes; these must be the Python composer's (which refuses aliases)
    get_single_node = _Composer.get_single_node
    compose_document = _Composer.compose_document
    compose_node = _Composer.compose_node
    check_node = _Composer.check_node
    get_node = _Composer.get_node


def load_yaml_text(text: str, deadline: float = float("inf")) -> Any:
    """The one YAML document of ``text`` (None if empty); YamlRefused or yaml.YAMLError."""
    loader = SafeLoader(text, deadline)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def read_yaml(path: str | os.PathLike[str], what: str, error: type[Exception] = ValueError, *,
              max_bytes: int = MAX_BYTES, deadline: float = float("inf")) -> Any:
    """The YAML document in ``path`` (None for an empty file); ``deadline`` is ``time.monotonic()``.

    Raises:
        error: one line naming ``what`` and the path when the file cannot be read, is larger than
            ``max_bytes``, is not YAML, uses aliases, nests too deep or is not read by ``deadline``.
    """
    try:
        with open(path, "rb") as f:  # read at most one byte past the limit (a FIFO or /dev/zero too)
            raw = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"cannot read {what} '{path}': {exc.strerror}") from None
    if len(raw) > max_bytes:
        raise error(f"{what} '{path}' is larger than {max_bytes} bytes: refused") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} '{path}': not UTF-8 text (byte {exc.start})") from None
    try:
        return load_yaml_text(text, deadline)
    except YamlRefused as exc:
        raise error(f"{what} '{path}': {exc}") from None
    except yaml.YAMLError as exc:
        raise error(f"{what} '{path}': invalid YAML: {str(exc).splitlines()[0]}") from None

