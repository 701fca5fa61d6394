"""The package's layers: ``core/`` and ``bag/`` import no ROS, every ``nodes/`` module uses rclpy,
and every import inside the package goes down the layers (or stays in its own layer):

=========  ==========================================  =============================================
layer      modules                                     why there
=========  ==========================================  =============================================
core       ``core/``, ``__init__.py``                  the model and planners; no ROS, no files
bag        ``bag/``, ``plotting.py``                   rosbag2 files; plots of plans (core) and bags
nodes      ``nodes/``, ``launch.py``,                  rclpy nodes; the launcher starts them as
           ``launch_child.py``                         processes (ROS-free itself)
view       ``view/``                                   the Foxglove bridge (nodes' QoS and messages)
commands   ``commands/``                               one module per subcommand; ``view`` starts
                                                       ``view.server``, so view sits below commands
cli        ``cli.py``                                  the ``microdubins`` entry point
=========  ==========================================  =============================================

A module may import from its own layer and those above it in this table, never from those
below (view imports nothing from commands; nothing imports cli).  Relative and absolute imports
count, inside functions too.  Checked statically (every import statement of every module) and,
for ROS, dynamically (importing all of ``core`` and ``bag`` in a fresh interpreter loads no ROS
module).
"""
from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "microdubins_ros"
#: The layers, lowest first: (name, top-level folders and modules of the package in it).
LAYERS = [("core", ("core", "__init__")), ("bag", ("bag", "plotting")),
          ("nodes", ("nodes", "launch", "launch_child")), ("view", ("view",)),
          ("commands", ("commands",)), ("cli", ("cli",))]


def is_ros(module: str) -> bool:
    """rclpy, the rosidl runtime, or a message/service/interface package."""
    top = module.split(".")[0]
    return top == "rclpy" or top.startswith("rosidl") or top.endswith(("_msgs", "_srvs", "_interfaces"))


def imported(path: Path, package: Path = PACKAGE) -> set[str]:
    """Absolute names of every module ``path`` (a file of ``package``) imports, relative imports
    resolved; ``from M import x`` gives ``M`` and ``M.x`` (x may be a module: ``from .. import cli``)."""
    tree = ast.parse(path.read_text(), str(path))
    parts = list(path.relative_to(package.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[:len(parts) - node.level + (1 if path.name == "__init__.py" else 0)]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            names.add(module)
            names.update(f"{module}.{a.name}" for a in node.names if a.name != "*")
    return names


def layer_of(parts: tuple[str, ...]) -> str | None:
    """The layer of a module given by its path in the package (``("core", "units")``), or None."""
    top = parts[0] if parts else "__init__"
    return next((name for name, members in LAYERS if top in members), None)


def layer_violations(package: Path) -> list[str]:
    """Every import in ``package`` (a folder) that goes up the layers, and every module no layer
    holds, one line each."""
    rank = {name: i for i, (name, _) in enumerate(LAYERS)}
    found = []
    for path in sorted(package.rglob("*.py")):
        where = path.relative_to(package).with_suffix("").parts
        own = layer_of(where)
        if own is None:
            found.append(f"{path.relative_to(package)}: in no layer (add it to LAYERS)")
            continue
        for name in sorted(imported(path, package)):
            head, *rest = name.split(".")
            if head != package.name:
                continue
            target = layer_of(tuple(rest))
            if target is None or rank[target] > rank[own]:
                found.append(f"{path.relative_to(package)} ({own}) imports {name} ({target})")
    return found


def modules(folder: str) -> list[Path]:
    return sorted((PACKAGE / folder).glob("*.py"))


def test_core_and_bag_import_no_ros_statically():
    offenders = {f"{p.parent.name}/{p.name}": sorted(m for m in imported(p) if is_ros(m))
                 for folder in ("core", "bag") for p in modules(folder)}
    assert {k: v for k, v in offenders.items() if v} == {}
    assert len(offenders) > 20  # both folders were found and read


def test_core_and_bag_load_no_ros_at_runtime():
    names = [f"microdubins_ros.{p.parent.name}.{p.stem}" for f in ("core", "bag") for p in modules(f)
             if p.stem != "__init__"]
    code = ("import sys\n" + "".join(f"import {n}\n" for n in names)
            + "tops = {m.split('.')[0] for m in sys.modules}\n"
              "print(','.join(sorted(t for t in tops if t == 'rclpy' or t.startswith('rosidl')"
              " or t.endswith(('_msgs', '_srvs', '_interfaces')))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == ""


def test_every_node_module_uses_rclpy():
    plain = [p.name for p in modules("nodes") if p.stem != "__init__"
             and not any(is_ros(m) for m in imported(p))]
    assert plain == []


def test_the_ros_check_recognises_ros_imports():
    assert is_ros("rclpy.node") and is_ros("geometry_msgs.msg") and is_ros("std_srvs.srv")
    assert is_ros("rcl_interfaces.msg") and is_ros("rosidl_runtime_py")
    assert not is_ros("numpy") and not is_ros("mcap_ros2.decoder") and not is_ros("microdubins_ros.core")


def test_every_import_goes_down_the_layers():
    assert layer_violations(PACKAGE) == []
    assert len(list(PACKAGE.rglob("*.py"))) > 80  # the whole package was found and read


@pytest.mark.parametrize("module, line, offender", [
    ("core/units.py", "from microdubins_ros.nodes import runner", "microdubins_ros.nodes.runner (nodes)"),
    ("core/units.py", "from .. import cli", "microdubins_ros.cli (cli)"),
    ("bag/errors.py", "def later():\n    from ..commands.replay import run",
     "microdubins_ros.commands.replay (commands)"),
    ("view/goals.py", "import microdubins_ros.commands.graph", "microdubins_ros.commands.graph (commands)"),
    ("nodes/control.py", "from ..view import server", "microdubins_ros.view.server (view)"),
])
def test_an_upward_import_is_caught(tmp_path: Path, module: str, line: str, offender: str):
    copy = tmp_path / PACKAGE.name
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert layer_violations(copy) == []
    with (copy / module).open("a") as f:
        f.write(f"\n\n{line}\n")
    found = layer_violations(copy)
    assert found and all(line.startswith(f"{module} ") for line in found), found
    assert any(line.endswith(f"imports {offender}") for line in found), found


def test_a_module_outside_every_layer_is_reported(tmp_path: Path):
    copy = tmp_path / PACKAGE.name
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "extra.py").write_text("import os\n")
    assert layer_violations(copy) == ["extra.py: in no layer (add it to LAYERS)"]
