"""Full message definition text for MCAP schemas, built by rosbag2's local-definition rule.

rosbag2 (``LocalMessageDefinitionSource``) stores the root ``.msg`` verbatim, then each
dependency once, depth-first in sorted order, each after a line of 80 ``=`` and ``MSG: name``.
Foxglove and ``mcap_ros2`` decode messages from this text, so it must match exactly.
"""
from __future__ import annotations

import json
import os
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

_TYPENAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$")
_MSG_FIELD = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r"(?:^|\n)#include\s+(?:\"|<)([a-zA-Z0-9_/]+)\.idl(?:\"|>)")
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string"})
_MAX_DEPTH = 50
DELIMITER = "=" * 80 + "\n"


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


@lru_cache(maxsize=None)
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
    path = share / "msg" / f"{name}{ext}"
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


def _full_text(root: str, ext: str, tag: str) -> str:
    seen: set[str] = set()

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


@lru_cache(maxsize=None)
def message_definition(type_name: str) -> MessageDefinition:
    """The schema rosbag2 would store for ``type_name`` (``.msg`` first, ``.idl`` fallback)."""
    try:
        split_type(type_name)
    except ValueError:
        return MessageDefinition(type_name, "unknown", "")
    try:
        return MessageDefinition(type_name, "ros2msg", _full_text(type_name, ".msg", "MSG"))
    except DefinitionNotFound:
        pass
    try:
        return MessageDefinition(type_name, "ros2idl", _full_text(type_name, ".idl", "IDL"))
    except DefinitionNotFound:
        return MessageDefinition(type_name, "unknown", "")


@lru_cache(maxsize=None)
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
