"""The package's layers: ``core/`` and ``bag/`` import no ROS, every ``nodes/`` module uses rclpy.

Checked twice: statically (every import statement of every module) and dynamically (importing
all of ``core`` and ``bag`` in a fresh interpreter loads no ROS module).
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "microdubins_ros"


def is_ros(module: str) -> bool:
    """rclpy, the rosidl runtime, or a message/service/interface package."""
    top = module.split(".")[0]
    return top == "rclpy" or top.startswith("rosidl") or top.endswith(("_msgs", "_srvs", "_interfaces"))


def imported(path: Path) -> set[str]:
    """Absolute names of every module ``path`` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = parts[:len(parts) - node.level + (1 if path.name == "__init__.py" else 0)]
                names.add(".".join(base + ([node.module] if node.module else [])))
            else:
                names.add(node.module or "")
    return names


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
