"""The package's layers, read from the source: imports point inward only, and the robot's control side has no ROS.

``control`` runs in a process of its own that must never become a DDS participant (control/isolated.py), so
it and everything it imports (core, hardware) may not import rclpy or a message package, at any depth of a
module (a function-level import counts too). No library module imports a tool, and ``ros`` does not import a
node. Relative imports are refused (the package uses absolute ones, which these checks can read). The control
process is also checked from outside in test_stack_processes.py (the libraries it maps).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).parents[1] / "mobmanip_ros"
ROS_ROOTS = ("rclpy", "rosidl_runtime_py", "builtin_interfaces", "std_srvs", "rcl_interfaces", "lifecycle_msgs")
ALLOWED = {
    "core": {"core"},
    "hardware": {"core", "hardware", "resources"},
    "control": {"core", "hardware", "control", "resources"},
    "sim": {"core", "hardware", "control", "sim", "resources"},
    "recording": {"recording", "resources"},
    "experiments": {"core", "hardware", "control", "sim", "recording", "experiments", "resources", "ros"},
    "tuning": {"core", "hardware", "control", "sim", "experiments", "tuning", "resources"},
    "ros": {"core", "hardware", "control", "recording", "resources", "ros"},
}
"""What each library layer may import from the package (nodes and tools are the outermost: anything inward)."""
ROS_FREE = ("core", "hardware", "control", "sim")
ROBOT_SIDE = ("core", "hardware", "control", "ros", "nodes")
"""What runs on the robot: no cluster client and no compiled kernels (issue 22's decision)."""
OFFLINE_ONLY = ("dask", "distributed", "numba", "llvmlite")


def imports(path: Path) -> set[str]:
    """Every module name ``path`` imports, at any depth."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            names.add(node.module if node.level == 0 else "." * node.level + (node.module or ""))
    return names


def is_ros(module: str) -> bool:
    root = module.split(".")[0]
    return root in ROS_ROOTS or root.endswith("_msgs")


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_a_layer_imports_only_what_lies_inside_it(layer: str) -> None:
    wrong = sorted(f"{path.relative_to(PACKAGE)}: {module}" for path in (PACKAGE / layer).rglob("*.py")
                   for module in imports(path) if module.startswith("mobmanip_ros.")
                   and module.split(".")[1] not in ALLOWED[layer])
    assert wrong == []


def test_no_module_imports_relatively() -> None:
    wrong = sorted(f"{path.relative_to(PACKAGE)}: {module}" for path in PACKAGE.rglob("*.py")
                   for module in imports(path) if module.startswith("."))
    assert wrong == []


@pytest.mark.parametrize("layer", ROS_FREE)
def test_the_control_side_imports_no_ros(layer: str) -> None:
    wrong = sorted(f"{path.relative_to(PACKAGE)}: {module}" for path in (PACKAGE / layer).rglob("*.py")
                   for module in imports(path) if is_ros(module))
    assert wrong == []


@pytest.mark.parametrize("layer", ROBOT_SIDE)
def test_the_robot_side_imports_no_cluster_client_and_no_compiler(layer: str) -> None:
    wrong = sorted(f"{path.relative_to(PACKAGE)}: {module}" for path in (PACKAGE / layer).rglob("*.py")
                   for module in imports(path) if module.split(".")[0] in OFFLINE_ONLY)
    assert wrong == []


def test_the_checks_see_a_violation(tmp_path: Path) -> None:
    """The reader finds function-level imports (a check that could not fail would be no check)."""
    source = tmp_path / "m.py"
    source.write_text("def f():\n    from rclpy.node import Node\n    import mobmanip_ros.tools.run\n"
                      "    from ..ros import x\n")
    found = imports(source)
    assert {"rclpy.node", "mobmanip_ros.tools.run", "..ros"} <= found
    assert is_ros("rclpy.node") and is_ros("sensor_msgs.msg")
