"""Full message definition text for MCAP schemas, built by rosbag2's local-definition rule.

rosbag2 (``LocalMessageDefinitionSource``) stores the root ``.msg`` verbatim, then each
dependency once, depth-first in sorted order, each after a line of 80 ``=`` and ``MSG: name``.
Foxglove and ``mcap_ros2`` decode messages from this text, so it must match exactly.

Service-event topics (``<service>/_service_event``, type ``pkg/srv/Name_Event``) get Jazzy's
service layout: the schema is named after the event type, but its text is that of the
*service*: a delimiter with ``SRV: pkg/srv/Name``, the ``.srv`` file verbatim (request,
``---``, response), then each dependency as ``MSG:`` (or ``IDL:`` when no ``.msg`` exists).
Jazzy labels it ``ros2msg`` only when some dependency was found as a ``.msg`` (``ros2idl`` when
the last one found was IDL) and ``unknown`` for a service of primitive fields only.
"""
from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from functools import cache
from pathlib import Path

_TYPENAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$")
_MSG_FIELD = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r"(?:^|\n)#include\s+(?:\"|<)([a-zA-Z0-9_/]+)\.idl(?:\"|>)")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string"})
_MAX_DEPTH = 50
DELIMITER = "=" * 80 + "\n"


#: rcl's introspection topic suffix and the event type's: ``/srv/`` in it, ``_Event`` at its end.
SERVICE_EVENT_SUFFIX = "/_service_event"
_EVENT_TYPE_SUFFIX = "_Event"


def is_service_event_topic(topic: str, type_name: str) -> bool:
    """rosbag2's test: the topic ends in ``/_service_event`` (and is longer) and the type
    contains ``/srv/`` and ends in ``_Event``."""
    return (len(topic) > len(SERVICE_EVENT_SUFFIX) and topic.endswith(SERVICE_EVENT_SUFFIX)
            and len(type_name) > len(_EVENT_TYPE_SUFFIX) and "/srv/" in type_name
            and type_name.endswith(_EVENT_TYPE_SUFFIX))


def service_name(event_topic: str) -> str:
    """``/add/_service_event`` -> ``/add``."""
    return event_topic[:-len(SERVICE_EVENT_SUFFIX)]


def service_type(event_type: str) -> str:
    """``pkg/srv/Name_Event`` -> ``pkg/srv/Name``."""
    return event_type[:-len(_EVENT_TYPE_SUFFIX)]


def definition_type(topic: str, type_name: str) -> str:
    """The type whose definition rosbag2 stores for a topic: the service for service events."""
    return service_type(type_name) if is_service_event_topic(topic, type_name) else type_name


class DefinitionNotFound(LookupError):
    """No definition file for a type in any share folder."""


@dataclass(frozen=True)
class MessageDefinition:
    """A schema as rosbag2 writes it: encoding (ros2msg, ros2idl or unknown) and text."""

    type_name: str
    encoding: str
    text: str


def share_prefixes() -> list[Path]:
    """Install prefixes to search: AMENT_PREFIX_PATH entries, else this interpreter's prefix."""
    raw = os.environ.get("AMENT_PREFIX_PATH", "")
    prefixes = [Path(p) for p in raw.split(os.pathsep) if p]
    if Path(sys.prefix) not in prefixes:
        prefixes.append(Path(sys.prefix))
    return prefixes


@cache
def package_share(package: str) -> Path | None:
    """The ``share/<package>`` folder of the first prefix that has the package, or None."""
    for prefix in share_prefixes():
        marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / package
        folder = prefix / "share" / package
        if marker.exists() or folder.is_dir():
            return folder
    return None


def split_type(type_name: str) -> tuple[str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (package, Type); ValueError if malformed."""
    match = _TYPENAME.match(type_name)
    if not match:
        raise ValueError(f"message type name not understood: {type_name!r}")
    return match.group(1), match.group(2)


def _read_definition(type_name: str, ext: str) -> str:
    package, name = split_type(type_name)
    share = package_share(package)
    if share is None:
        raise DefinitionNotFound(type_name)
    path = share / ("srv" if ext == ".srv" else "msg") / f"{name}{ext}"
    try:
        with open(path, encoding="utf-8", newline="") as handle:
            return handle.read()
    except OSError:
        raise DefinitionNotFound(type_name) from None


def msg_dependencies(text: str, package: str) -> list[str]:
    """Sorted, unique non-primitive field types of a ``.msg`` text, bare names prefixed."""
    deps: set[str] = set()
    for match in _MSG_FIELD.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return sorted(deps)


def idl_dependencies(text: str) -> list[str]:
    """Sorted, unique ``#include`` targets of an ``.idl`` text."""
    return sorted({m.group(1) for m in _IDL_INCLUDE.finditer(text)})


def _full_text(root: str, ext: str, tag: str, seen: set[str] | None = None) -> str:
    seen = set() if seen is None else seen

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {root} nests too deeply")
        text = _read_definition(type_name, ext)
        package = split_type(type_name)[0]
        deps = msg_dependencies(text, package) if ext == ".msg" else idl_dependencies(text)
        out = text
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out += "\n" + DELIMITER + f"{tag}: {dep}\n" + append(dep, depth - 1)
        return out

    if ext == ".idl":
        return DELIMITER + f"{tag}: {root}\n" + append(root, _MAX_DEPTH)
    return append(root, _MAX_DEPTH)


def _service_text(root: str) -> MessageDefinition:
    """Jazzy's service layout (see the module docstring); DefinitionNotFound without a .srv."""
    text = _read_definition(root, ".srv")
    out = DELIMITER + f"SRV: {root}\n" + text
    deps = msg_dependencies(text, split_type(root)[0]) or idl_dependencies(text)
    encoding = "unknown"
    seen_msg: set[str] = set()    # rosbag2 keeps one seen-set per format: MSG and IDL apart
    seen_idl: set[str] = set()
    for dep in deps:
        if dep in seen_msg:
            continue
        seen_msg.add(dep)
        # as rosbag2 does, the MSG delimiter is written before the lookup, so an IDL fallback
        # follows an empty "MSG: dep" section
        out += "\n" + DELIMITER + f"MSG: {dep}\n"
        try:
            out += _full_text(dep, ".msg", "MSG", seen_msg)
            encoding = "ros2msg"
        except DefinitionNotFound:
            if dep not in seen_idl:
                seen_idl.add(dep)
                out += "\n" + _full_text(dep, ".idl", "IDL", seen_idl)   # its own IDL header
                encoding = "ros2idl"
    return MessageDefinition(root, encoding, out)


SERVICE_PARTS = ("_Request", "_Response")


@cache
def service_part_definition(type_name: str) -> MessageDefinition:
    """The ``ros2msg`` schema of one half of a service, ``pkg/srv/Name_Request`` or
    ``_Response``, as foxglove_bridge advertises services: the ``.srv`` text before (or after)
    its ``---`` line, then each dependency as ``MSG:``; encoding ``unknown`` and no text when
    the ``.srv`` or a dependency's ``.msg`` is missing."""
    part = next((s for s in SERVICE_PARTS if type_name.endswith(s)), "")
    try:
        package = split_type(type_name)[0]
        if not part or "/srv/" not in type_name:
            raise DefinitionNotFound(type_name)
        lines = _read_definition(type_name[:-len(part)], ".srv").splitlines(keepends=True)
        cut = next(i for i, line in enumerate(lines) if line.strip() == "---")
        text = "".join(lines[:cut] if part == "_Request" else lines[cut + 1:])
        seen: set[str] = set()
        for dep in msg_dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                text += "\n" + DELIMITER + f"MSG: {dep}\n" + _full_text(dep, ".msg", "MSG", seen)
    except (ValueError, DefinitionNotFound, StopIteration, RecursionError):
        return MessageDefinition(type_name, "unknown", "")
    return MessageDefinition(type_name, "ros2msg", text)


@cache
def message_definition(type_name: str) -> MessageDefinition:
    """The schema rosbag2 would store for ``type_name`` (``.msg`` first, ``.idl`` fallback;
    a ``pkg/srv/Name`` service in Jazzy's service layout, see :func:`definition_type`)."""
    try:
        split_type(type_name)
    except ValueError:
        return MessageDefinition(type_name, "unknown", "")
    if "/srv/" in type_name:
        try:
            return _service_text(type_name)
        except DefinitionNotFound:
            return MessageDefinition(type_name, "unknown", "")
    try:
        return MessageDefinition(type_name, "ros2msg", _full_text(type_name, ".msg", "MSG"))
    except DefinitionNotFound:
        pass
    try:
        return MessageDefinition(type_name, "ros2idl", _full_text(type_name, ".idl", "IDL"))
    except DefinitionNotFound:
        return MessageDefinition(type_name, "unknown", "")


@cache
def installed_type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` hash from the installed ``share/<pkg>/msg/<T>.json``, or ''."""
    try:
        package, name = split_type(type_name)
    except ValueError:
        return ""
    share = package_share(package)
    if share is None:
        return ""
    try:
        data = json.loads((share / "msg" / f"{name}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    full = f"{package}/msg/{name}"
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""
