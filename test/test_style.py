"""Style: ruff (pycodestyle, pyflakes, bugbear, import order) over the package, tests and tools."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean() -> None:
    ruff = shutil.which("ruff")
    if ruff is None:
        pytest.fail("ruff is not installed; run scripts/bootstrap.sh")
    result = subprocess.run([ruff, "check", "mobmanip_ros", "test", "setup.py"], cwd=ROOT, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def test_core_imports_no_ros_can_or_mcap() -> None:
    forbidden = ("rclpy", "can", "cantools", "mcap", "sensor_msgs", "geometry_msgs", "nav_msgs", "rosidl")
    for path in (ROOT / "mobmanip_ros" / "core").rglob("*.py"):
        for line in path.read_text().splitlines():
            words = line.split()
            if words[:1] in (["import"], ["from"]) and len(words) > 1:
                top = words[1].split(".")[0]
                assert top not in forbidden, f"{path.name} imports {top}: the core must stay ROS-free"
