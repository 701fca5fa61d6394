"""Stack namespaces: where a stack's names go when it runs in a namespace (``/lab1``).

The nodes create their topics and services with relative names (``robots/poses``, ``field``,
``reset``), so a node's namespace moves them; with no namespace they resolve to the absolute
names of a stack at the root (``/robots/poses``).  Two names stay absolute in the code, as in
every ROS package: ``/clock`` (rclpy's TimeSource subscribes it) and ``/diagnostics`` (what
diagnostic tools read).  A namespaced stack must not share them with another rig (one clock per
simulator; the planner acts on contact reports), so :func:`ros_args` remaps both into the
namespace, as Nav2's multi-robot launch remaps ``/tf`` to ``tf``.  ``/rosout`` and
``/parameter_events`` stay global: every message names its node.

:func:`resolve` is how the tools read a stack name given on their command line: ``--namespace
/lab1`` makes ``/robots/poses`` (or ``robots/poses``) mean ``/lab1/robots/poses``.  ROS-free.
"""
from __future__ import annotations

import re
from collections.abc import Collection

#: Absolute names that a namespace leaves where they are (each message names its node).
GLOBAL_TOPICS = ("/rosout", "/parameter_events")
#: Conventionally absolute names that a namespaced stack remaps into its namespace.
REMAPPED_TOPICS = ("/clock", "/diagnostics")

_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def check_namespace(text: str | None) -> str:
    """``text`` as a namespace: ``""`` for none (``""`` or ``/``), else ``/a`` or ``/a/b`` (a
    relative ``lab1`` made absolute, a trailing ``/`` dropped).  ValueError (one line) for a name
    ROS refuses."""
    ns = (text or "").strip()
    if ns in ("", "/"):
        return ""
    tokens = ns.strip("/").split("/")
    if "//" in ns or not all(_TOKEN.fullmatch(t) for t in tokens):
        raise ValueError(f"not a ROS namespace: {text!r} (tokens of letters, digits and _, "
                         "not starting with a digit, joined by /, e.g. /lab1)")
    return "/" + "/".join(tokens)


def ros_args(namespace: str) -> list[str]:
    """The ``--ros-args`` rules (without that flag) that put a node in ``namespace`` with the
    stack's remapped absolute names; ``[]`` for no namespace (today's names, unchanged)."""
    ns = check_namespace(namespace)
    if not ns:
        return []
    out = ["-r", f"__ns:={ns}"]
    for name in REMAPPED_TOPICS:
        out += ["-r", f"{name}:={ns}{name}"]
    return out


def resolve(name: str, namespace: str) -> str:
    """The absolute name a stack name means in ``namespace``: ``/robots/poses`` or
    ``robots/poses`` in ``/lab1`` is ``/lab1/robots/poses``; a name already inside the
    namespace, a global one (``/rosout``) and a private ``~/...`` one are left as they are
    (the latter made absolute under the namespace is the node's business)."""
    ns = check_namespace(namespace)
    name = name.strip()
    if name.startswith("~"):
        return name
    absolute = name if name.startswith("/") else "/" + name
    if not ns or absolute in GLOBAL_TOPICS or absolute == ns or absolute.startswith(ns + "/"):
        return absolute
    return ns + absolute


def strip(name: str, namespace: str) -> str | None:
    """``name`` as the stack at the root would call it: ``/lab1/robots/poses`` in ``/lab1`` is
    ``/robots/poses``; None for a name outside the namespace (another rig's).  The identity with
    no namespace."""
    ns = check_namespace(namespace)
    if not ns:
        return name
    if name.startswith(ns + "/"):
        return name[len(ns):]
    return None


def relative(name: str) -> str:
    """The relative spelling of a root name (``/robots/markers`` -> ``robots/markers``): what a
    node creates so that its namespace moves it."""
    return name.lstrip("/")


#: The topic every stack publishes: what tells a bag's stack namespace (:func:`stack_namespace`).
ANCHOR_TOPIC = "/robots/poses"


def stack_namespace(topics: Collection[str], anchor: str = ANCHOR_TOPIC) -> str:
    """The namespace of the stack whose topics these are (a bag's): ``""`` when ``anchor`` is
    among them, else the one prefix of a ``<ns><anchor>`` among them (a recorder in ``/lab1``),
    else ``""`` (none, or several rigs)."""
    if anchor in topics:
        return ""
    found = {t[:-len(anchor)] for t in topics if t.endswith(anchor) and len(t) > len(anchor)}
    return found.pop() if len(found) == 1 else ""
