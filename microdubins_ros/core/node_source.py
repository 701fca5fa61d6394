"""The parameter names a node module declares, read from its source without importing it (the
launcher is ROS-free and must refuse a bad config before it starts anything).

A node of this package declares its parameters as the fields of one dataclass passed to
``declare_parameters(self, SomeParameters)`` (``nodes/parameters.py``); the fields are read from
the class and its bases, following ``from .x import Name`` within the package.  A module whose
source cannot be read, or that declares its parameters some other way, gives None: unknown.
"""
from __future__ import annotations

import ast
import importlib.util
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

#: Parameters rclpy declares on every node (``qos_overrides.*`` too, by prefix).
ROS_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
ROS_PREFIXES = ("qos_overrides.",)


@dataclass(frozen=True)
class NodeSource:
    """One module's declared ``parameters`` (None when they cannot be told from its source)."""

    module: str
    parameters: frozenset[str] | None


def _source(module: str) -> tuple[ast.Module, str] | None:
    """(syntax tree, package) of ``module``'s ``.py`` source, or None if there is none to read."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    try:
        tree = ast.parse(Path(spec.origin).read_text(encoding="utf-8"), spec.origin)
    except (OSError, SyntaxError, UnicodeDecodeError, ValueError):
        return None
    package = module if spec.submodule_search_locations is not None else module.rpartition(".")[0]
    return tree, package


def _dataclass_names(tree: ast.Module) -> list[str]:
    """Names of the classes passed as second argument to ``declare_parameters(...)``."""
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and len(node.args) >= 2:
            func = node.func
            called = func.id if isinstance(func, ast.Name) else func.attr if isinstance(func, ast.Attribute) else ""
            if called == "declare_parameters" and isinstance(node.args[1], ast.Name):
                names.append(node.args[1].id)
    return names


def _imported_from(tree: ast.Module, package: str, name: str) -> str | None:
    """The absolute module ``name`` is imported from at the top of ``tree``, or None."""
    for stmt in tree.body:
        if isinstance(stmt, ast.ImportFrom) and any((a.asname or a.name) == name for a in stmt.names):
            if not stmt.level:
                return stmt.module
            base = package.split(".")[:len(package.split(".")) - stmt.level + 1]
            return ".".join(base + ([stmt.module] if stmt.module else []))
    return None


def _fields(tree: ast.Module, package: str, name: str, depth: int = 0) -> set[str] | None:
    """Annotated field names of class ``name`` (defined in ``tree`` or imported) and its bases."""
    if depth > 8:
        return None
    cls = next((s for s in tree.body if isinstance(s, ast.ClassDef) and s.name == name), None)
    if cls is None:
        origin = _imported_from(tree, package, name)
        found = _source(origin) if origin else None
        return None if found is None else _fields(found[0], found[1], name, depth + 1)
    out = {s.target.id for s in cls.body if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)}
    for base in cls.bases:
        if isinstance(base, ast.Name):
            more = _fields(tree, package, base.id, depth + 1)
            if more is None:
                return None
            out |= more
    return out


def read_node_source(module: str) -> NodeSource:
    """What ``module``'s source declares (unknown when there is no source to read)."""
    found = _source(module)
    if found is None:
        return NodeSource(module, None)
    tree, package = found
    classes = _dataclass_names(tree)
    names: set[str] | None = set() if classes else None
    for cls in classes:
        fields = _fields(tree, package, cls)
        names = None if fields is None or names is None else names | fields
    return NodeSource(module, None if names is None else frozenset(names))


def is_ros_parameter(name: str) -> bool:
    """True for the parameters rclpy itself declares (``use_sim_time``, ``qos_overrides.…``)."""
    return name in ROS_PARAMETERS or name.startswith(ROS_PREFIXES)


def suggest(word: str, choices: Iterable[object]) -> str:
    """``" (did you mean 'x'?)"`` for the closest of ``choices`` to ``word`` (difflib), else ''."""
    import difflib
    close = difflib.get_close_matches(word, sorted(str(c) for c in choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
