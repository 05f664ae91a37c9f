"""Full ``ros2msg`` definitions, with their dependencies, as rosbag2 writes them into MCAP schemas.

The ``.msg`` files come from the ament index (``share/<pkg>/msg/<Type>.msg``), which is where both a
ROS install and the PyPI wheels put them. The schema text is the type's own definition, then each
type it uses, depth first, once each, after a line of 80 ``=`` and ``MSG: pkg/Type``. The type hashes
come from the same place.
"""
from __future__ import annotations

import json
import re
from functools import cache
from pathlib import Path

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80
CONSTANT = re.compile(r"^\S+\s+[A-Za-z_][A-Za-z0-9_]*\s*=")


def split_type(type_name: str) -> tuple[str, str]:
    """('sensor_msgs', 'JointState') from 'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState'."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a message type name: {type_name!r}")


def msg_file(package: str, name: str, suffix: str = ".msg") -> Path:
    """``share/<package>/msg/<name><suffix>``; ``FileNotFoundError`` if the package or the file is not
    installed."""
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        share = get_package_share_directory(package)
    except PackageNotFoundError:
        raise FileNotFoundError(f"no installed package {package} (for {package}/{name})") from None
    path = Path(share) / "msg" / f"{name}{suffix}"
    if not path.is_file():
        raise FileNotFoundError(f"no message definition {path}")
    return path


@cache
def type_hash(type_name: str) -> str:
    """The type's ``RIHS01_<sha256>`` hash (REP 2011) as rosidl computed it when the package was built: the
    ``share/<pkg>/msg/<Type>.json`` it installs beside the .msg, the value rclpy reports for a topic."""
    package, name = split_type(type_name)
    path = msg_file(package, name, ".json")
    wanted = f"{package}/msg/{name}"
    for entry in json.loads(path.read_text()).get("type_hashes", []):
        if entry.get("type_name") == wanted:
            return str(entry["hash_string"])
    raise FileNotFoundError(f"{path} has no type hash of {wanted}")


def field_types(text: str, package: str) -> list[str]:
    """The non-primitive field types of a .msg text, as 'pkg/Type'."""
    out = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if CONSTANT.match(line):
            continue
        type_token = line.split()[0]
        base = re.sub(r"\[.*\]$", "", type_token)
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        out.append(base if "/" in base else f"{package}/{base}")
    return out


@cache
def full_definition(type_name: str) -> str:
    """The rosbag2 ``ros2msg`` schema text of ``type_name`` (e.g. 'sensor_msgs/msg/JointState')."""
    package, name = split_type(type_name)
    main = msg_file(package, name).read_text()
    parts, seen = [main.rstrip("\n")], set()

    def visit(text: str, pkg: str) -> None:
        for dep in field_types(text, pkg):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_name = split_type(dep)
            dep_text = msg_file(dep_pkg, dep_name).read_text()
            parts.append(f"{SEPARATOR}\nMSG: {dep_pkg}/{dep_name}\n{dep_text.rstrip()}")
            visit(dep_text, dep_pkg)

    visit(main, package)
    return "\n".join(parts) + "\n"
