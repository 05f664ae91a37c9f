"""package.xml against the rosdep database and the code: every key is one rosdistro defines (the list in
test/rosdep_keys.yaml, looked up there with its source), every imported third-party module has a key, and
the license named is the LICENSE file's."""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
KEYS = yaml.safe_load((ROOT / "test" / "rosdep_keys.yaml").read_text())["keys"]
DEPEND_TAGS = ("depend", "build_depend", "buildtool_depend", "exec_depend", "test_depend", "build_export_depend")
MODULE_KEYS = {"rclpy": "rclpy", "ament_index_python": "ament_index_python", "builtin_interfaces": "builtin_interfaces",
               "rcl_interfaces": "rcl_interfaces", "std_msgs": "std_msgs", "std_srvs": "std_srvs",
               "sensor_msgs": "sensor_msgs", "geometry_msgs": "geometry_msgs", "nav_msgs": "nav_msgs",
               "trajectory_msgs": "trajectory_msgs", "diagnostic_msgs": "diagnostic_msgs", "tf2_msgs": "tf2_msgs",
               "lifecycle_msgs": "lifecycle_msgs",
               "pinocchio": "pinocchio", "numpy": "python3-numpy", "scipy": "python3-scipy", "yaml": "python3-yaml",
               "can": "python3-can", "cantools": "python3-cantools-pip", "mcap": "mcap-ros2-support",
               "lz4": "mcap-ros2-support", "zstandard": "mcap-ros2-support", "matplotlib": "python3-matplotlib",
               "tqdm": "python3-tqdm"}
"""The key that provides each third-party module the package imports (mcap brings lz4 and zstandard)."""
OPTIONAL = {"can_remote", "distributed"}
"""Imported only inside functions of offline tools: python-can-remote by a benchmark (the transport it compares
against), Dask's distributed by ``--scheduler`` (setup.py's ``cluster`` extra; never by a node)."""


def package() -> ET.Element:
    return ET.parse(ROOT / "package.xml").getroot()


def depends() -> dict[str, str]:
    return {e.text.strip(): e.tag for tag in DEPEND_TAGS for e in package().iter(tag)}


def test_every_key_is_in_the_checked_list_and_the_list_has_no_stale_entries() -> None:
    keys = depends()
    assert sorted(set(keys) - set(KEYS)) == [], "keys not looked up in rosdistro (add them with their source)"
    assert sorted(set(KEYS) - set(keys)) == [], "listed keys package.xml no longer uses"
    for key, entry in KEYS.items():
        assert entry["source"] in ("jazzy/distribution.yaml", "rosdep/python.yaml", "rosdep/base.yaml"), key
        kind = entry["noble"].split(":")[0]
        assert kind in ("ros", "apt", "pip"), (key, entry)
        assert (kind == "ros") == (entry["source"] == "jazzy/distribution.yaml"), (key, entry)
        assert kind != "pip" or key.endswith("-pip") or key == "mcap-ros2-support", (key, entry)


def test_no_middleware_is_pinned_and_no_build_type_is_a_key() -> None:
    keys = depends()
    assert not [k for k in keys if k.startswith("rmw_")]
    assert "ament_python" not in keys
    assert package().find("export/build_type").text == "ament_python"


def imported_modules() -> set[str]:
    out = set()
    for path in (ROOT / "mobmanip_ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                out.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                out.add(node.module.split(".")[0])
    return out - set(sys.stdlib_module_names) - {"mobmanip_ros", "__future__"}


def test_every_imported_module_has_its_key_as_an_exec_depend() -> None:
    keys = depends()
    third_party = imported_modules() - OPTIONAL
    assert sorted(third_party - set(MODULE_KEYS)) == [], "an import with no known rosdep key"
    missing = {m: MODULE_KEYS[m] for m in third_party if keys.get(MODULE_KEYS[m]) != "exec_depend"}
    assert missing == {}


def test_the_license_is_the_license_file() -> None:
    assert package().find("license").text == "Apache-2.0"
    text = (ROOT / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text
    assert 'license="Apache-2.0"' in (ROOT / "setup.py").read_text()
