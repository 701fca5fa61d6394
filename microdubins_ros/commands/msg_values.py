"""Messages and service requests filled from YAML, for ``topic pub`` and ``service call``.

``rosidl_runtime_py`` (ros2cli's ``set_message_fields``) is not among the PyPI wheels, so this
is a small setter with the same rules: a YAML mapping of field names, nested mappings for
nested messages, lists for sequences (of values or of mappings), ints taken for floats; and
ros2 topic pub's two shorthands, ``now`` for a ``builtin_interfaces/Time`` field and ``auto``
for a ``std_msgs/Header`` (its stamp set at each publication, its frame_id empty).  Every
mistake (bad YAML, a field the type does not have, a value of the wrong kind) is one
:class:`UsageError` line naming the field.  No rclpy: the message classes are plain Python.
"""
from __future__ import annotations

import re
from typing import Any

import yaml

from .tool_args import UsageError

#: A type name as given on the command line: ``pkg/Name``, ``pkg/msg/Name`` or ``pkg/srv/Name``.
TYPE_NAME = re.compile(r"[A-Za-z]\w*/(?:(?:msg|srv)/)?[A-Za-z]\w*")
TIME_TYPE = "builtin_interfaces/Time"
HEADER_TYPE = "std_msgs/Header"


def looks_like_type(text: str) -> bool:
    """True for ``pkg/srv/Name`` or ``pkg/Name`` (what tells a TYPE from YAML values)."""
    return TYPE_NAME.fullmatch(text) is not None


def parse_values(text: str) -> dict[str, Any]:
    """The YAML mapping of field values (empty text or ``{}``: none); UsageError otherwise."""
    try:
        values = yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" (line {where.line + 1}, column {where.column + 1})" if where is not None else ""
        problem = getattr(exc, "problem", None) or type(exc).__name__
        raise UsageError(f"bad YAML values{at}: {problem}") from None
    if values is None:
        return {}
    if not isinstance(values, dict):
        raise UsageError(f"the values must be a YAML mapping of fields, e.g. '{{data: hi}}' (got {text!r})")
    return values


def service_class(type_name: str) -> Any:
    """The service class of ``pkg/srv/Name`` (or ``pkg/Name``); UsageError if it names none."""
    from ..nodes.messages import interface_module
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "srv", parts[1]]
    if not looks_like_type(type_name) or parts[1] != "srv":
        raise UsageError(f"not a service type: {type_name!r} (pkg/srv/Name)")
    try:
        module = interface_module(parts[0], "srv")
    except ImportError:
        raise UsageError(f"service type {type_name!r} is not installed") from None
    cls = getattr(module, parts[2], None)
    if cls is None or not all(hasattr(cls, a) for a in ("Request", "Response")):
        raise UsageError(f"service type {type_name!r} is not installed")
    return cls


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types")


def _type_text(msg: Any) -> str:
    """``pkg/msg/Name`` of a message instance (rosidl's module path: ``pkg.msg._name``)."""
    cls = type(msg)
    return f"{cls.__module__.split('.')[0]}/{cls.__module__.split('.')[1]}/{cls.__name__}"


def _element_class(slot_type: Any) -> Any:
    """The message class of a sequence/array slot's elements, or None for basic values."""
    from rosidl_parser import definition as d

    from .graph import import_type
    value_type = getattr(slot_type, "value_type", None)
    if isinstance(value_type, d.NamespacedType):
        return import_type("/".join(value_type.namespaced_name()))
    return None


def set_fields(msg: Any, values: dict[str, Any], path: str = "") -> list[Any]:
    """Fill ``msg`` from ``values`` (see the module doc); the Time and Header objects to stamp
    at each publication (``now``, ``auto``). UsageError for any mistake, naming the field."""
    fields = msg.get_fields_and_field_types()
    slots = dict(zip(fields, getattr(msg, "SLOT_TYPES", (None,) * len(fields)), strict=True))
    stamps: list[Any] = []
    for key, value in values.items():
        name = f"{path}{key}"
        if not isinstance(key, str) or key not in fields:
            raise UsageError(f"{_type_text(msg)} has no field {name!r} (fields: {', '.join(fields) or 'none'})")
        current = getattr(msg, key)
        if _is_message(current):
            kind = fields[key]
            if value == "now" and kind == TIME_TYPE:
                stamps.append(current)
            elif value == "auto" and kind == HEADER_TYPE:
                stamps.append(current.stamp)
            elif isinstance(value, dict):
                stamps += set_fields(current, value, f"{name}.")
            else:
                raise UsageError(f"field {name!r} is a {kind} message: give a mapping of its fields"
                                 + (" or 'now'" if kind == TIME_TYPE else " or 'auto'" if kind == HEADER_TYPE else ""))
            continue
        element = _element_class(slots[key])
        if element is not None:
            if not isinstance(value, list):
                raise UsageError(f"field {name!r} is a sequence of {fields[key]}: give a list of mappings")
            items = []
            for i, item in enumerate(value):
                if not isinstance(item, dict):
                    raise UsageError(f"item {i} of field {name!r} must be a mapping of fields")
                obj = element()
                stamps += set_fields(obj, item, f"{name}[{i}].")
                items.append(obj)
            value = items
        _assign(msg, key, value, name, fields[key])
    return stamps


#: Integer field types and their ranges.
_INTS = {f"{sign}int{bits}": ((0, 2**bits - 1) if sign else (-2**(bits - 1), 2**(bits - 1) - 1))
         for sign in ("", "u") for bits in (8, 16, 32, 64)}
_FLOATS = ("float", "double", "long double")
_COLLECTION = re.compile(r"sequence<(?P<seq>[^,>]+(?:<\d+>)?)(?:, (?P<bound>\d+))?>|(?P<arr>[^\[]+)\[(?P<size>\d+)\]")


def check_value(kind: str, value: Any) -> Any:
    """``value`` (from YAML) as a value of the rosidl field type ``kind`` (``double``,
    ``sequence<int32>``, ``double[9]``, ``string<8>``, ...), as ros2cli converts it (ints for
    floats, scalars for strings); ValueError saying why not. rosidl's setters check nothing
    unless ROS_PYTHON_CHECK_FIELDS=1, so the check is here."""
    collection = _COLLECTION.fullmatch(kind)
    if collection:
        if not isinstance(value, list):
            raise ValueError("give a list")
        element = collection["seq"] or collection["arr"]
        size, bound = collection["size"], collection["bound"]
        if size is not None and len(value) != int(size):
            raise ValueError(f"give exactly {size} items (got {len(value)})")
        if bound is not None and len(value) > int(bound):
            raise ValueError(f"give at most {bound} items (got {len(value)})")
        items = [check_value(element, v) for v in value]
        return items
    if kind == "boolean":
        if not isinstance(value, bool):
            raise ValueError("give true or false")
        return value
    if kind in _FLOATS:
        return _number(value, float, "give a number")
    if kind in _INTS or kind in ("octet", "byte", "char"):
        lo, hi = _INTS.get(kind, (0, 255))
        number = _number(value, int, "give a whole number")
        if not lo <= number <= hi:
            raise ValueError(f"out of range {lo} to {hi}")
        return bytes([number]) if kind in ("octet", "byte") else number
    if kind in ("string", "wstring") or kind.startswith(("string<", "wstring<")):
        if isinstance(value, (dict, list)) or value is None:
            raise ValueError("give a text")
        text = value if isinstance(value, str) else str(value).lower() if isinstance(value, bool) else str(value)
        limit = re.fullmatch(r"w?string<(\d+)>", kind)
        if limit and len(text) > int(limit[1]):
            raise ValueError(f"at most {limit[1]} characters")
        return text
    return value


def _number(value: Any, kind: type, refusal: str) -> Any:
    """An int or float of ``kind`` from a YAML number, or from a text that is one (PyYAML reads
    ``1e-3`` as text: ros2cli's ``float('1e-3')`` takes it, so does this); never a bool."""
    if isinstance(value, bool) or isinstance(value, float) and kind is int:
        raise ValueError(refusal)
    if isinstance(value, (int, float)):
        return kind(value)
    if isinstance(value, str):
        try:
            return kind(value.strip())
        except ValueError:
            pass
    raise ValueError(refusal)


def _assign(msg: Any, key: str, value: Any, name: str, kind: str) -> None:
    """``msg.key = value`` once :func:`check_value` took it; a refusal as one UsageError."""
    if not _COLLECTION.fullmatch(kind) or not isinstance(value, list) or not value or not _is_message(value[0]):
        try:
            value = check_value(kind, value)
        except ValueError as exc:
            raise UsageError(f"bad value for field {name!r} ({kind}): {value!r}: {exc}") from None
    try:
        setattr(msg, key, value)
    except (AssertionError, TypeError, ValueError, OverflowError) as exc:
        detail = str(exc).strip().splitlines()[0] if str(exc).strip() else "wrong kind of value"
        raise UsageError(f"bad value for field {name!r} ({kind}): {value!r}: {detail}") from None


def stamp_all(stamps: list[Any], now_ns: int) -> None:
    """Set every Time of ``stamps`` to ``now_ns``."""
    for stamp in stamps:
        stamp.sec, stamp.nanosec = divmod(now_ns, 1_000_000_000)
