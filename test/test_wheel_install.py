"""The package as a wheel in a fresh venv (issue 23 item 1): it overwrites none of the venv's files (an executable
named ``activate`` replaced the venv's own activate script), and every console script imports its ``main``.
The executables are named as their nodes, or start with ``mobmanip_``."""
from __future__ import annotations

import ast
import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

pytestmark = pytest.mark.needs_ros
ROOT = Path(__file__).resolve().parents[1]


def console_scripts() -> dict[str, str]:
    """name -> "module:main", from setup.py."""
    for node in ast.walk(ast.parse((ROOT / "setup.py").read_text())):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    pairs = (ast.literal_eval(e).split("=") for e in value.elts)
                    return {name.strip(): target.strip() for name, target in pairs}
    raise AssertionError("setup.py has no console_scripts")


def test_executables_are_named_as_their_nodes_or_carry_the_package_prefix() -> None:
    for name, target in console_scripts().items():
        module = target.split(":")[0]
        is_node = module == f"mobmanip_ros.nodes.{name}"
        assert is_node or name.startswith("mobmanip_"), f"{name} ({target}): neither a node's name nor mobmanip_*"


def digests(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


def test_the_wheel_overwrites_no_file_of_a_fresh_venv_and_every_script_imports_its_main(tmp_path: Path) -> None:
    source = tmp_path / "src"
    shutil.copytree(ROOT, source, ignore=shutil.ignore_patterns(".venv", ".git", "__pycache__", "build", "*.egg-info",
                                                                 ".pytest_cache", ".hypothesis", ".ruff_cache"))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "-w",
                    str(wheels), str(source)], check=True, capture_output=True, timeout=300)
    [wheel] = wheels.glob("mobmanip_ros-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    before = digests(venv)
    subprocess.run([sys.executable, "-m", "pip", "--python", str(venv / "bin" / "python"), "install", "--quiet",
                    "--no-deps", str(wheel)], check=True, capture_output=True, timeout=300)
    after = digests(venv)
    assert {f for f, h in before.items() if after.get(f) != h} == set(), "files of the venv overwritten"
    scripts = console_scripts()
    assert {f"bin/{name}" for name in scripts} <= set(after) - set(before)
    # Its dependencies are this venv's: the fresh one adds its site folders (their own .pth files too, as
    # pinocchio's wheel needs), then imports every main.
    site = next((venv / "lib").glob("python3*/site-packages"))
    folders = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    (site / "deps.pth").write_text("".join(f"import site; site.addsitedir({f!r})\n" for f in folders))
    probe = ("import importlib, sys\n"
             "for target in sys.argv[1:]:\n"
             "    module, attr = target.split(':')\n"
             "    m = importlib.import_module(module)\n"
             "    assert callable(getattr(m, attr)), target\n"
             "    assert str(m.__file__).startswith(sys.prefix), (target, m.__file__)\n")
    done = subprocess.run([str(venv / "bin" / "python"), "-c", probe, *scripts.values()], capture_output=True,
                          text=True, timeout=300, cwd=tmp_path,     # the ROS wheels' libraries: this venv's
                          env={"PATH": "/usr/bin:/bin", "AMENT_PREFIX_PATH": os.environ["AMENT_PREFIX_PATH"],
                               "LD_LIBRARY_PATH": os.environ.get("LD_LIBRARY_PATH", "")})
    assert done.returncode == 0, done.stderr[-3000:]
