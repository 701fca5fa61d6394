"""Print the messages on a topic as YAML-like text or CSV (like `ros2 topic echo`).

The type comes from the graph unless given as the second argument (then the topic need not
exist yet). QoS as ros2 chooses it: the --qos-profile preset (sensor_data), its reliability
and durability matched to the publishers; any --qos-* override builds the profile from the
preset and the overrides alone, without matching.
"""
from __future__ import annotations

import argparse
import array
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy

from ..core.names import resolve
from .tool_args import UsageError, add_namespace_argument, count, positive_float, ros_env

# rclpy's short keys (QoSPresetProfiles / *Policy.short_keys() of Jazzy's rclpy; a test checks
# they still agree), spelled here so that building the parser does not import rclpy.
QOS_PROFILES = ("unknown", "default", "system_default", "sensor_data", "services_default",
                "parameters", "parameter_events", "action_status_default", "best_available")
QOS_HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
QOS_RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
QOS_DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
QOS_LIVELINESS = ("system_default", "automatic", "manual_by_topic", "unknown", "best_available")
DEFAULT_PROFILE = "sensor_data"


#: echo's on/off switches as (flags, help), named as in ``ros2 topic echo``.
SWITCHES: list[tuple[tuple[str, ...], str]] = [
    (("--csv",), "one line of comma-separated values per message (all fields, recursively)"),
    (("--no-arr",), "print array fields as their type and length only"),
    (("--no-str",), "print string fields as their length only"),
    (("-i", "--include-message-info"), "also print each message's info (timestamps, sequence numbers)"),
    (("--raw",), "print the serialized (CDR) bytes instead of the fields"),
    (("--no-lost-messages",), "do not report messages the middleware lost (reported on stderr)"),
    (("--flow-style",), "print each message as one YAML flow mapping ({a: 1, b: [..]})"),
    (("--once",), "print one message and exit"),
    (("--no-daemon",), "accepted for ros2's sake: there is no daemon, discovery is direct"),
    (("-f", "--full-length"), "print every item and character (no truncation)"),
]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("topic", help="topic name, e.g. /robots/poses")
    add_namespace_argument(parser)
    parser.add_argument("message_type", nargs="?",
                        help="message type, e.g. geometry_msgs/msg/PoseArray (default: the "
                             "topic's type in the graph)")
    parser.add_argument("--qos-profile", choices=QOS_PROFILES, default=DEFAULT_PROFILE,
                        help=f"QoS preset to subscribe with (default: {DEFAULT_PROFILE})")
    parser.add_argument("--qos-depth", type=count, metavar="N",
                        help="queue depth (overrides the preset's; 0 keeps it)")
    parser.add_argument("--qos-history", choices=QOS_HISTORY,
                        help="history (overrides the preset's; default keep_last)")
    parser.add_argument("--qos-reliability", choices=QOS_RELIABILITY,
                        help="reliability (overrides the preset's; default: compatible with "
                             "the publishers)")
    parser.add_argument("--qos-durability", choices=QOS_DURABILITY,
                        help="durability (overrides the preset's; default: compatible with "
                             "the publishers)")
    parser.add_argument("--qos-liveliness", choices=QOS_LIVELINESS,
                        help="liveliness (overrides the preset's)")
    parser.add_argument("--qos-liveliness-lease-duration-seconds", type=positive_float,
                        metavar="S", help="liveliness lease duration (overrides the preset's)")
    parser.add_argument("--field", metavar="A.B",
                        help="print only this field; '.' selects sub-fields, e.g. "
                             "poses or header.stamp")
    parser.add_argument("--filter", dest="filter_expr", metavar="EXPR",
                        help="print only messages for which this Python expression of m (the "
                             "message, or the --field) is true, e.g. \"m.data == 'hi'\"")
    parser.add_argument("--wait", "--spin-time", dest="wait", type=positive_float, default=5.0,
                        metavar="S",
                        help="seconds to wait for the topic to appear (default 5)")
    parser.add_argument("--timeout", type=positive_float,
                        help="exit 1 if nothing arrives in this time [s]")
    for flags, help_text in SWITCHES:
        parser.add_argument(*flags, action="store_true", help=help_text)
    parser.add_argument("--max-items", type=count, default=16,
                        help="show at most this many items of a sequence (0 = all; default 16)")
    parser.add_argument("-l", "--truncate-length", type=positive_int, metavar="N",
                        help="cut sequences, strings and bytes after N (ros2's default is 128; "
                             "without it only sequences are cut, at --max-items)")


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1."""
    value = count(text)
    if value < 1:
        raise UsageError(f"must be >= 1: {text!r}")
    return value


# -- formatting ----------------------------------------------------------------------------
def _slot_types(msg: Any) -> Sequence[Any]:
    fields = msg.get_fields_and_field_types()
    return getattr(msg, "SLOT_TYPES", (None,) * len(fields))


def _type_name(field_type: Any) -> str:
    from rosidl_parser import definition as d
    if isinstance(field_type, d.BasicType):
        return field_type.typename
    if isinstance(field_type, d.AbstractString):
        return "string"
    if isinstance(field_type, d.AbstractWString):
        return "wstring"
    if isinstance(field_type, d.NamedType):
        return field_type.name
    if isinstance(field_type, d.NamespacedType):
        return "/".join(field_type.namespaced_name())
    return "unknown"


def array_summary(value: Any, field_type: Any) -> str:
    """What ``--no-arr`` prints for an array field (rosidl_runtime_py's wording)."""
    from rosidl_parser import definition as d
    if isinstance(field_type, d.Array):
        return f"<array type: {_type_name(field_type.value_type)}[{field_type.size}]>"
    if isinstance(field_type, d.BoundedSequence):
        return (f"<sequence type: {_type_name(field_type.value_type)}"
                f"[{field_type.maximum_size}], length: {len(value)}>")
    if isinstance(field_type, d.UnboundedSequence):
        return f"<sequence type: {_type_name(field_type.value_type)}, length: {len(value)}>"
    return "unknown"


def string_summary(value: str) -> str:
    """What ``--no-str`` prints for a string field."""
    return f"<string length: <{len(value)}>>"


def _is_msg(v: Any) -> bool:
    return hasattr(v, "get_fields_and_field_types")


def _cut(text: str, chars: int | None) -> str:
    """A string truncated to ``chars`` characters plus '...' (ros2's --truncate-length)."""
    return text[:chars] + "..." if chars is not None and len(text) > chars else text


def to_yaml(value: Any, indent: int = 0, max_items: int = 16, no_arr: bool = False,
            no_str: bool = False, chars: int | None = None) -> list[str]:
    """Lines of a ROS message, list or scalar in the style of `ros2 topic echo` (at most
    ``max_items`` items of a sequence, 0 = all; strings cut after ``chars``)."""
    pad = "  " * indent
    if _is_msg(value):
        lines = []
        for name, field_type in zip(value.get_fields_and_field_types(), _slot_types(value), strict=True):
            v = getattr(value, name)
            if no_arr and _is_seq(v) and field_type is not None:
                lines.append(f"{pad}{name}: {_scalar(array_summary(v, field_type), 0)}")
            elif no_str and isinstance(v, str):
                lines.append(f"{pad}{name}: {_scalar(string_summary(v), 0)}")
            elif _is_msg(v) or (_is_seq(v) and len(v) and _is_msg(v[0])):
                lines.append(f"{pad}{name}:")
                lines += to_yaml(v, indent + 1, max_items, no_arr, no_str, chars)
            else:
                lines.append(f"{pad}{name}: {_scalar(v, max_items, no_str, chars)}")
        return lines
    if _is_seq(value):
        items = list(value)
        shown = items if max_items <= 0 else items[:max_items]
        lines = []
        for item in shown:
            sub = to_yaml(item, indent + 1, max_items, no_arr, no_str, chars)
            lines.append(f"{pad}- {sub[0].lstrip()}")
            lines += sub[1:]
        if len(shown) < len(items):
            lines.append(f"{pad}- '...' # {len(items) - len(shown)} more")
        return lines
    return [f"{pad}{_scalar(value, max_items, no_str, chars)}"]


def _is_seq(v: Any) -> bool:
    return isinstance(v, (list, tuple)) or (hasattr(v, "tolist") and not isinstance(v, (str, bytes)))


def _scalar(v: Any, max_items: int, no_str: bool = False, chars: int | None = None) -> str:
    if _is_seq(v):
        items = list(v.tolist() if hasattr(v, "tolist") else v)
        tail = ", ..." if max_items > 0 and len(items) > max_items else ""
        items = items if max_items <= 0 else items[:max_items]
        return "[" + ", ".join(_scalar(i, 0, no_str, chars) for i in items) + tail + "]"
    if isinstance(v, str):
        v = string_summary(v) if no_str else _cut(v, chars)
        return repr(v) if v == "" or v.strip() != v or ":" in v else v
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, bytes):  # byte / uint8 fields (e.g. DiagnosticStatus.level) as numbers
        return str(v[0]) if len(v) == 1 else "[" + ", ".join(str(b) for b in v) + "]"
    return str(v)


def to_csv(msg: Any, max_items: int = 0, no_arr: bool = False, no_str: bool = False,
           chars: int | None = None) -> str:
    """One line of values, every field recursively, as ``ros2 topic echo --csv`` prints it."""
    limit = max_items if max_items > 0 else None

    def text(value: Any, field_type: Any = None) -> str:
        if isinstance(value, (list, tuple, array.array, numpy.ndarray)):
            if no_arr and field_type is not None:
                return array_summary(value, field_type)
            out = []
            for i, item in enumerate(value):
                if limit is not None and i >= limit:
                    out.append("...")
                    break
                out.append(text(item))
            return ",".join(out)
        if _is_msg(value):
            return to_csv(value, max_items, no_arr, no_str, chars)
        if isinstance(value, str):
            if no_str:
                return string_summary(value)
            return _cut(value, chars)
        if isinstance(value, bytes) and chars is not None and len(value) > chars:
            return str(value[:chars] + b"...")
        return str(value.item() if hasattr(value, "item") else value)

    return ",".join(text(getattr(msg, name), field_type) for name, field_type in
                    zip(msg.get_fields_and_field_types(), _slot_types(msg), strict=True))


def field_path(text: str | None) -> list[str] | None:
    """``--field a.b`` as ['a', 'b'] (empty parts dropped, as ros2 does); UsageError if none."""
    if text is None:
        return None
    parts = [p for p in text.split(".") if p]
    if not parts:
        raise UsageError(f"invalid --field value {text!r}")
    return parts


def select(msg: Any, path: list[str] | None) -> Any:
    """The field of ``msg`` at ``path`` (AttributeError if a part is missing)."""
    for part in path or ():
        if not _is_msg(msg) or part not in msg.get_fields_and_field_types():
            raise AttributeError(f"{type(msg).__name__} has no field {part!r}")
        msg = getattr(msg, part)
    return msg


def render(sub: Any, args: argparse.Namespace, info: dict | None = None) -> str:
    """One (selected) message's output, the ``---`` line included (CSV: just the line);
    ``info`` (``-i``) first: a YAML block, or (CSV) its values before the fields."""
    if not _is_msg(sub):            # a plain field or --raw bytes: as Python prints it, like ros2
        head = "" if info is None else _info_yaml(info)
        return f"{head}{sub}\n---\n"
    items, chars = limits(args)
    if args.csv:
        line = to_csv(sub, items, args.no_arr, args.no_str, chars)
        if info is not None:
            line = ",".join(map(str, info.values())) + "," + line
        return line + "\n"
    head = "" if info is None else _info_yaml(info)
    if args.flow_style:
        import yaml
        plain = to_plain(sub, items, args.no_arr, args.no_str, chars)
        return head + yaml.safe_dump(plain, sort_keys=False, default_flow_style=True,
                                     allow_unicode=True, width=float("inf")) + "---\n"
    return head + "\n".join(to_yaml(sub, 0, items, args.no_arr, args.no_str, chars)) + "\n---\n"


def _info_yaml(info: dict) -> str:
    import yaml
    return yaml.safe_dump(dict(info)) + "---\n"


def compile_filter(expr: str | None) -> Any:
    """``--filter``: a Python expression over ``m`` (the selected field), compiled up front."""
    if expr is None:
        return None
    try:
        return compile(expr, "--filter", "eval")
    except SyntaxError as exc:
        raise UsageError(f"invalid --filter expression {expr!r}: {exc.msg}") from None


def passes(code: Any, sub: Any) -> bool:
    """Whether ``sub`` passes the filter (an error in the expression: UsageError)."""
    if code is None:
        return True
    import builtins
    try:
        return bool(eval(code, {"__builtins__": builtins}, {"m": sub}))
    except Exception as exc:   # the user's expression: any error is theirs, one line
        raise UsageError(f"--filter failed: {type(exc).__name__}: {exc}") from None


def to_plain(value: Any, max_items: int = 0, no_arr: bool = False, no_str: bool = False,
             chars: int | None = None, field_type: Any = None) -> Any:
    """A message as plain dicts, lists and scalars (for ``--flow-style``), cut as ros2 cuts:
    a sequence longer than ``max_items`` keeps that many items and a '...' one."""
    if _is_msg(value):
        return {name: to_plain(getattr(value, name), max_items, no_arr, no_str, chars, ft)
                for name, ft in zip(value.get_fields_and_field_types(), _slot_types(value), strict=True)}
    if isinstance(value, bytes):
        return value[0] if len(value) == 1 else list(value)
    if _is_seq(value):
        if no_arr and field_type is not None:
            return array_summary(value, field_type)
        items = list(value.tolist() if hasattr(value, "tolist") else value)
        out = [to_plain(v, max_items, no_arr, no_str, chars) for v in
               (items if max_items <= 0 else items[:max_items])]
        return out + ["..."] if 0 < max_items < len(items) else out
    if isinstance(value, str):
        return string_summary(value) if no_str else _cut(value, chars)
    return value.item() if hasattr(value, "item") else value


def limits(args: argparse.Namespace) -> tuple[int, int | None]:
    """(sequence items shown, 0 = all; string characters shown, None = all): -f shows all,
    -l N cuts both at N (ros2), else --max-items cuts sequences only."""
    if args.full_length:
        return 0, None
    if args.truncate_length is not None:
        return args.truncate_length, args.truncate_length
    return args.max_items, None


# -- QoS -----------------------------------------------------------------------------------
def overrides_given(args: argparse.Namespace) -> bool:
    return any(getattr(args, name) is not None for name in (
        "qos_depth", "qos_history", "qos_reliability", "qos_durability", "qos_liveliness",
        "qos_liveliness_lease_duration_seconds"))


def choose_qos(args: argparse.Namespace, publishers: list[Any]) -> Any:
    """ros2 topic echo's profile: the preset with the overrides, or (no override) the preset
    with reliability and durability each matched to what every publisher offers."""
    from rclpy import qos
    from rclpy.duration import Duration
    profile = qos.QoSPresetProfiles.get_from_short_key(args.qos_profile)
    if overrides_given(args):
        if args.qos_history:
            profile.history = qos.QoSHistoryPolicy.get_from_short_key(args.qos_history)
        if args.qos_durability:
            profile.durability = qos.QoSDurabilityPolicy.get_from_short_key(args.qos_durability)
        if args.qos_reliability:
            profile.reliability = qos.QoSReliabilityPolicy.get_from_short_key(args.qos_reliability)
        if args.qos_liveliness:
            profile.liveliness = qos.QoSLivelinessPolicy.get_from_short_key(args.qos_liveliness)
        if args.qos_liveliness_lease_duration_seconds:
            profile.liveliness_lease_duration = Duration(
                nanoseconds=int(args.qos_liveliness_lease_duration_seconds * 1e9))
        if args.qos_depth:
            profile.depth = args.qos_depth
        elif profile.durability == qos.QoSDurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
            profile.depth = 1
        return profile
    if not publishers:
        return profile
    reliable = [p.qos_profile.reliability == qos.ReliabilityPolicy.RELIABLE for p in publishers]
    latched = [p.qos_profile.durability == qos.DurabilityPolicy.TRANSIENT_LOCAL
               for p in publishers]
    if any(reliable) and not all(reliable):
        print("some, but not all, publishers offer reliable: subscribing best effort",
              file=sys.stderr)
    if any(latched) and not all(latched):
        print("some, but not all, publishers offer transient_local: subscribing volatile",
              file=sys.stderr)
    profile.reliability = qos.ReliabilityPolicy.RELIABLE if all(reliable) \
        else qos.ReliabilityPolicy.BEST_EFFORT
    profile.durability = qos.DurabilityPolicy.TRANSIENT_LOCAL if all(latched) \
        else qos.DurabilityPolicy.VOLATILE
    return profile


def _lost(status: Any) -> None:
    print(f"a message was lost: total count change {status.total_count_change}, "
          f"total count {status.total_count}", file=sys.stderr)


def message_class(type_name: str) -> Any:
    """The class of 'pkg/msg/Type' (or 'pkg/Type', 'pkg/srv/Name_Event'); UsageError if not."""
    from .graph import import_type
    return import_type(type_name)


def run(args: argparse.Namespace) -> int:
    path = field_path(args.field)
    code = compile_filter(args.filter_expr)
    if args.raw and (path is not None or args.csv):
        raise UsageError("--raw prints the serialized bytes: not with --field or --csv")
    cls = message_class(args.message_type) if args.message_type else None
    if cls is not None and path is not None:
        try:
            select(cls(), path)
        except AttributeError as exc:
            raise UsageError(f"invalid --field {args.field!r}: {exc}") from None
    ros_env()
    from rclpy.executors import SingleThreadedExecutor

    from .graph import make_node
    topic = resolve(args.topic, args.namespace)   # /x (or x) is NS/x with --namespace NS
    ctx, node = make_node("microdubins_echo", args.namespace)
    executor = SingleThreadedExecutor(context=ctx)
    try:
        if cls is None:
            deadline = time.monotonic() + args.wait
            types: list[str] = []
            while not types and time.monotonic() < deadline:
                types = dict(node.get_topic_names_and_types()).get(topic, [])
                time.sleep(0.05)
            if not types:
                raise UsageError(f"topic {topic} not found within {args.wait:g} s")
            if len(types) > 1:
                raise UsageError(f"topic {topic} has more than one type ({', '.join(types)}): "
                                 "give the type as the second argument")
            cls = message_class(types[0])
            if path is not None:
                try:
                    select(cls(), path)
                except AttributeError as exc:
                    raise UsageError(f"invalid --field {args.field!r}: {exc}") from None
        profile = choose_qos(args, node.get_publishers_info_by_topic(topic))
        got = False  # whether anything was printed (the messages are not kept)

        def on_msg(msg: Any, info: dict) -> None:
            nonlocal got
            sub = select(msg, path)
            if not passes(code, sub):
                return
            got = True
            sys.stdout.write(render(sub, args, info if args.include_message_info else None))
            sys.stdout.flush()

        callbacks = None
        if not args.no_lost_messages:
            from rclpy.event_handler import SubscriptionEventCallbacks
            callbacks = SubscriptionEventCallbacks(message_lost=_lost)
        try:
            # rclpy 7.1 types the callback (msg) only; it calls one taking (msg, info) with the info
            node.create_subscription(cls, topic, on_msg, profile, raw=args.raw,  # type: ignore[arg-type]
                                     event_callbacks=callbacks)
        except Exception as exc:     # UnsupportedEventTypeError: this rmw has no lost events
            if callbacks is None or type(exc).__name__ != "UnsupportedEventTypeError":
                raise
            node.create_subscription(cls, topic, on_msg, profile, raw=args.raw)  # type: ignore[arg-type]  # as above
        executor.add_node(node)
        start = time.monotonic()
        while ctx.ok():
            executor.spin_once(timeout_sec=0.1)
            if args.once and got:
                return 0
            if args.timeout and not got and time.monotonic() - start > args.timeout:
                print(f"microdubins echo: nothing on {topic} within {args.timeout:g} s", file=sys.stderr)
                return 1
        return 0
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        ctx.try_shutdown()
