"""The interface reference in docs/ cannot drift from the code.

Parameter tables (docs/ros-interface.md, docs/recording.md) against the frozen dataclasses the
nodes declare their parameters from: every declared parameter has a row, every row names a
declared parameter, and type, default and range agree.  Topic and service tables against what
the running nodes really create (the bundled launch config, with the recorder enabled too).

Table format: a node's tables stand under a ``## ...`` heading that says ``node `NAME```; the
robot parameters shared by the simulator and the planner under a heading with ``(`/**`)``.  A
table is known by its first header cell (Topic, Service, Parameter).  Name cells hold the
names in backticks (topic rows may add notes; ``<name>`` stands for each robot); Default is a
YAML value in backticks, or the word *unset*; Range is ``LO to HI`` (numbers, ``2^N``,
``2^N − 1``) or empty; Live is ``yes`` (a set takes effect while the node runs) or ``no``
(read-only).
"""
from __future__ import annotations

import dataclasses
import io
import json
import math
import pathlib
import re
import threading
from collections.abc import Callable
from typing import Any

import pytest
import yaml

import helpers
from microdubins_ros.launch import Launcher, load_config
from microdubins_ros.nodes.camera_detector import CameraDetectorParameters
from microdubins_ros.nodes.client import StackClient
from microdubins_ros.nodes.parameters import FleetParameters, default_of
from microdubins_ros.nodes.planner import PlannerParameters
from microdubins_ros.nodes.recorder import RecorderParameters
from microdubins_ros.nodes.simulator import SimulatorParameters
from microdubins_ros.nodes.tracker_bridge import TrackerBridgeParameters

DOCS = pathlib.Path(__file__).resolve().parents[1] / "docs"
REFERENCE = (DOCS / "ros-interface.md", DOCS / "recording.md")
SHARED = "/**"
PARAMETERS = {SHARED: FleetParameters, "simulator": SimulatorParameters,
              "planner": PlannerParameters, "recorder": RecorderParameters,
              "camera_detector": CameraDetectorParameters, "tracker_bridge": TrackerBridgeParameters}
#: The nodes of the default stack (their running endpoints are checked too).
NODES = ("simulator", "planner", "recorder")
#: Every rclpy node has these; the reference does not list them.
STANDARD_TOPICS = {"/rosout", "/parameter_events"}
STANDARD_SERVICES = {"describe_parameters", "get_parameter_types", "get_parameters", "get_type_description",
                     "list_parameters", "set_parameters", "set_parameters_atomically"}
STANDARD_PARAMETERS = {"use_sim_time", "start_type_description_service"}
ROS_TYPES = {bool: "bool", int: "int", float: "double", str: "string"}
GRAPH_TIMEOUT = 30.0
#: What the recorder of the fixture records (it refuses to record nothing): its one subscription.
RECORDED = ("/clock", "rosgraph_msgs/msg/Clock")


# -- the documents -----------------------------------------------------------------------------
def _cells(line: str) -> list[str]:
    """The cells of a table row (a backslash-escaped pipe stays in its cell)."""
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def read_tables(paths=REFERENCE) -> dict[tuple[str, str], list[dict[str, str]]]:
    """{(node or "/**", first header cell): rows as {header: cell}} of every reference table."""
    tables: dict[tuple[str, str], list[dict[str, str]]] = {}
    for path in paths:
        owner, header = None, None
        lines = path.read_text(encoding="utf-8").splitlines()
        for i, line in enumerate(lines):
            if line.startswith("## "):
                m = re.search(r"node `(\w+)`", line)
                owner = m.group(1) if m else SHARED if f"(`{SHARED}`)" in line else None
            elif not line.startswith("|"):
                header = None
            elif header is None and i + 1 < len(lines) and re.fullmatch(r"\|(\s*:?-+:?\s*\|)+", lines[i + 1]):
                header = _cells(line)
                key = (owner, header[0])
                assert owner is None or key not in tables, f"{path.name}: two {header[0]} tables for {owner}"
                tables.setdefault(key, [])
            elif header is not None and not re.fullmatch(r"\|[\s:|-]*", line):
                row = _cells(line)
                assert len(row) == len(header), f"{path.name}:{i + 1}: {len(row)} cells, header has {len(header)}"
                tables[(owner, header[0])].append(dict(zip(header, row, strict=False)))
    return {k: v for k, v in tables.items() if k[0] is not None}


def ticked(cell: str) -> list[str]:
    """The backticked spans of a cell."""
    return re.findall(r"`([^`]*)`", cell)


def number(text: str) -> float:
    """A range bound: a number, 2^N or 2^N − 1."""
    text = text.strip().replace("−", "-")
    m = re.fullmatch(r"2\^(\d+)(\s*-\s*1)?", text)
    return float(2 ** int(m.group(1)) - (1 if m.group(2) else 0)) if m else float(text)


def documented_default(cell: str) -> Any:
    values = ticked(cell)
    if values:
        return yaml.safe_load(values[0])
    assert cell.split(" ")[0] == "unset", f"Default {cell!r}: neither a `YAML value` nor 'unset'"
    return None


def documented_range(cell: str) -> tuple[float | None, float | None]:
    if not cell:
        return None, None
    lo, sep, hi = cell.partition(" to ")
    assert sep, f"Range {cell!r} is not 'LO to HI'"
    return number(lo), number(hi)


def parameter_rows(owner: str) -> dict[str, dict[str, str]]:
    """{name: row} of the parameter table of ``owner``; a name in two rows is an error."""
    rows: dict[str, dict[str, str]] = {}
    for row in read_tables().get((owner, "Parameter"), []):
        names = ticked(row["Parameter"])
        assert names, f"{owner}: a parameter row without a `name`: {row}"
        for name in names:
            assert name not in rows, f"{owner}: parameter {name} has two rows"
            rows[name] = row
    return rows


# -- the code ----------------------------------------------------------------------------------
def ros_type(f: dataclasses.Field) -> str:
    """The parameter type as the tables write it: bool, int, double, string, string[], double[]."""
    value = default_of(f)
    if value is None:
        return f.metadata["unset_type"]
    if isinstance(value, list):
        return ROS_TYPES[type(value[0])] + "[]"
    return ROS_TYPES[type(value)]


def same(a: Any, b: Any) -> bool:
    """Equal and of the same types throughout (1 is not 1.0 nor true for a ROS parameter)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, list):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def row_for(f: dataclasses.Field) -> str:
    """The table row a declared parameter would need (for the failure message)."""
    lo, hi = f.metadata["range"]
    span = "" if lo is None else f"{lo:g} to {hi:g}"
    default = "unset" if default_of(f) is None else f"`{json.dumps(default_of(f))}`"
    meaning = f.metadata["description"].replace("|", "\\|")
    live = "no" if f.metadata["read_only"] else "yes"
    return f"| `{f.name}` | {ros_type(f)} | {default} | {span} | | {live} | {meaning} |"


def declared(owner: str) -> dict[str, dataclasses.Field]:
    return {f.name: f for f in dataclasses.fields(PARAMETERS[owner])}


# -- parameters: tables against the dataclasses --------------------------------------------------
@pytest.mark.parametrize("owner", list(PARAMETERS))
def test_parameter_table_matches_the_declarations(owner):
    fields = declared(owner)
    rows = parameter_rows(owner)
    if owner != SHARED and issubclass(PARAMETERS[owner], FleetParameters):
        shared = parameter_rows(SHARED)
        assert not set(shared) & set(rows), f"{owner}: rows also in the shared table: {set(shared) & set(rows)}"
        rows.update(shared)
    missing = [row_for(fields[n]) for n in fields if n not in rows]
    assert not missing, f"{owner}: declared parameters without a row, e.g.\n" + "\n".join(missing)
    extra = sorted(set(rows) - set(fields))
    assert not extra, f"{owner}: rows for parameters {PARAMETERS[owner].__name__} does not declare: {extra}"
    wrong = []
    for name, f in fields.items():
        row = rows[name]
        if row["Type"] != ros_type(f):
            wrong.append(f"{name}: type {row['Type']!r}, declared {ros_type(f)!r}")
        if not same(documented_default(row["Default"]), default_of(f)):
            wrong.append(f"{name}: default {row['Default']!r}, declared {default_of(f)!r}")
        doc_range, range_ = documented_range(row["Range"]), f.metadata["range"]
        if doc_range != tuple(None if v is None else float(v) for v in range_):
            wrong.append(f"{name}: range {row['Range']!r}, declared {range_}")
        live = "no" if f.metadata["read_only"] else "yes"
        if row.get("Live") != live:
            wrong.append(f"{name}: Live {row.get('Live')!r}, declared {live!r} (read_only={f.metadata['read_only']})")
    assert not wrong, f"{owner}: rows that disagree with the code:\n" + "\n".join(wrong)


def test_table_parser_sees_every_reference_table():
    tables = read_tables()
    kinds = {"simulator": {"Topic", "Service", "Parameter"}, "planner": {"Topic", "Service", "Parameter"},
             "recorder": {"Topic", "Service", "Parameter"}, SHARED: {"Parameter"}}
    for owner, want in kinds.items():
        assert {kind for o, kind in tables if o == owner} == want, owner
    for rows in tables.values():
        assert rows


def test_cell_formats():
    """Defaults compare with their types, ranges parse, escaped pipes stay in their cells."""
    assert not same(documented_default("`1`"), 1.0) and not same(documented_default("`true`"), 1)
    assert same(documented_default("`[-1.5707963267948966]` (−π/2)"), [-0.5 * math.pi])
    assert documented_default("unset") is None and documented_default('`""` (the first)') == ""
    assert documented_range("0 to 2^31 − 1") == (0.0, 2.0 ** 31 - 1) and documented_range("") == (None, None)
    assert _cells("| `a` | \\|B\\| |") == ["`a`", "|B|"]


# -- topics and services: tables against the running nodes ---------------------------------------
def wait_until(condition: Callable[[], Any], timeout: float = GRAPH_TIMEOUT) -> Any:
    """``helpers.wait_until`` with this module's deadline."""
    return helpers.wait_until(condition, timeout)


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    """The bundled launch config, recorder enabled (recording ``RECORDED``), and a graph probe."""
    config = load_config()
    params = dict(config.params)
    recorder = dict(params.get("recorder", {}).get("ros__parameters", {}))
    recorder.update(output=str(tmp_path_factory.mktemp("docs_reference") / "bag"), topics=[RECORDED[0]])
    params["recorder"] = {"ros__parameters": recorder}
    nodes = tuple(dataclasses.replace(n, enabled=True) if n.name == "recorder" else n for n in config.nodes)
    config = dataclasses.replace(config, nodes=nodes, params=params)
    log = io.StringIO()
    launcher = Launcher(config, out=log)
    runner = threading.Thread(target=launcher.run, name="launcher", daemon=True)
    client = None
    try:
        launcher.start()
        runner.start()
        client = StackClient("docs_reference_probe", use_sim_time=False)
        yield Graph(client.node, config.node_params("simulator")["robot_names"], log)
    finally:
        if client is not None:
            client.close()
        launcher.request_stop()
        if runner.ident is None:
            launcher.stop()
        runner.join(timeout=config.stop_timeout + 5.0)
        assert not runner.is_alive(), "the launcher did not stop"


class Graph:
    """What the running nodes offer, seen from a node in a private context."""

    def __init__(self, node, robots: list[str], log: io.StringIO) -> None:
        self.node, self.robots, self.log = node, robots, log

    def endpoints(self, name: str) -> dict[str, set[tuple[str, str]]]:
        """{"pub"|"sub"|"srv": {(name, type)}} of node ``name``, standard endpoints left out."""
        n = self.node
        queries = {"pub": n.get_publisher_names_and_types_by_node,
                   "sub": n.get_subscriber_names_and_types_by_node,
                   "srv": n.get_service_names_and_types_by_node}
        out = {}
        for kind, query in queries.items():
            try:
                found = query(name, "/")
            except Exception:  # not discovered yet (NodeNameNonExistentError)
                found = []
            out[kind] = {(t, ty) for t, types in found for ty in types
                         if t not in STANDARD_TOPICS and t.removeprefix(f"/{name}/") not in STANDARD_SERVICES}
        return out

    def parameter_names(self, name: str) -> set[str] | None:
        """The parameters node ``name`` has declared (ListParameters), or None on timeout."""
        from rcl_interfaces.srv import ListParameters

        cli = self.node.create_client(ListParameters, f"/{name}/list_parameters")
        try:
            if not cli.wait_for_service(timeout_sec=GRAPH_TIMEOUT):
                return None
            future = cli.call_async(ListParameters.Request())
            if not wait_until(future.done):
                return None
            return set(future.result().result.names)
        finally:
            self.node.destroy_client(cli)

    def expand(self, names: list[str]) -> list[str]:
        return [n.replace("<name>", r) for n in names for r in (self.robots if "<name>" in n else [n])]


def documented_endpoints(graph: Graph, node: str) -> dict[str, set[tuple[str, str]]]:
    """{"pub"|"sub"|"srv": {(name, type)}} as the reference tables of ``node`` state them."""
    tables = read_tables()
    out: dict[str, set[tuple[str, str]]] = {"pub": set(), "sub": set(), "srv": set()}
    for kind, column in (("Topic", "Topic"), ("Service", "Service")):
        for row in tables.get((node, kind), []):
            names = [n for n in ticked(row[column]) if n.startswith("/")]
            types = ticked(row["Type"])
            assert names and len(types) == 1, f"{node}: {kind} row needs `/names` and one `type`: {row}"
            direction = row["Dir"] if kind == "Topic" else "srv"
            assert direction in out, f"{node}: Dir {direction!r} is neither pub nor sub"
            out[direction].update((n, types[0]) for n in graph.expand(names))
    if node == "recorder":  # "subscribes to every topic it records"
        out["sub"].add(RECORDED)
    return out


@pytest.mark.ros
@pytest.mark.parametrize("node", NODES)
def test_topics_and_services_match_the_running_node(stack, node):
    want = documented_endpoints(stack, node)
    wait_until(lambda: stack.endpoints(node) == want)  # discovery: equal, or the deadline
    got = stack.endpoints(node)
    for kind in ("pub", "sub", "srv"):
        assert got[kind] == want[kind], (
            f"{node} {kind}: undocumented {sorted(got[kind] - want[kind])}, "
            f"documented but absent {sorted(want[kind] - got[kind])}\n--- launcher log:\n{stack.log.getvalue()}")


@pytest.mark.ros
@pytest.mark.parametrize("node", NODES)
def test_running_node_declares_exactly_its_dataclass(stack, node):
    names = stack.parameter_names(node)
    assert names is not None, f"{node}: no answer from list_parameters\n{stack.log.getvalue()}"
    assert names - STANDARD_PARAMETERS == set(declared(node)), (
        f"{node}: declared at run time but not in {PARAMETERS[node].__name__}: "
        f"{sorted(names - STANDARD_PARAMETERS - set(declared(node)))}; "
        f"in the dataclass but not declared: {sorted(set(declared(node)) - names)}")
