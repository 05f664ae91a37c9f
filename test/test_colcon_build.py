"""The package builds with colcon and its installed executables run after sourcing install/setup.bash."""
from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

pytestmark = pytest.mark.needs_ros
ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("package.xml", "setup.py", "setup.cfg", "resource", "mobmanip_ros", "config")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    colcon = shutil.which("colcon")
    if colcon is None:
        pytest.fail("colcon is not installed; run scripts/bootstrap.sh")
    ws = tmp_path_factory.mktemp("ws")
    pkg = ws / "src" / "mobmanip_ros"
    pkg.mkdir(parents=True)
    for name in SOURCES:
        src = ROOT / name
        if src.is_dir():
            shutil.copytree(src, pkg / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, pkg / name)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run([colcon, "build", "--packages-select", "mobmanip_ros"], cwd=ws, env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws


def run_sourced(ws: Path, command: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(["bash", "-c", f"source {ws}/install/setup.bash && {command}"], cwd="/", env=env,
                          capture_output=True, text=True, timeout=120)


def test_installed_executable_runs_from_ament_share(workspace: Path) -> None:
    exe = workspace / "install" / "mobmanip_ros" / "lib" / "mobmanip_ros" / "mobmanip_export_urdf"
    assert exe.is_file()
    out = workspace / "robot.urdf"
    result = run_sourced(workspace, f"{exe} -o {out}")
    assert result.returncode == 0, result.stderr
    assert "<robot name=\"mobmanip\">" in out.read_text()
    where = run_sourced(workspace, "python3 -c 'import mobmanip_ros.resources as r, mobmanip_ros as m; "
                                   "print(r.share_directory()); print(m.__file__)'")
    share, module = where.stdout.split()
    assert Path(share) == workspace / "install" / "mobmanip_ros" / "share" / "mobmanip_ros"
    assert str(workspace / "install") in module, "the installed package, not the source tree, must be imported"


def test_colcon_test_runs_a_selection_and_writes_nothing_to_stderr(tmp_path: Path) -> None:
    """``colcon test`` as a robot's CI runs it: pytest.ini's filters keep the third-party DeprecationWarnings
    out, so colcon reports no stderr section (it prints one for any output there)."""
    colcon = shutil.which("colcon")
    pkg = tmp_path / "src" / "mobmanip_ros"
    pkg.mkdir(parents=True)
    for name in (*SOURCES, "pytest.ini", "test"):
        (shutil.copytree if (ROOT / name).is_dir() else shutil.copy2)(ROOT / name, pkg / name)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    # test_recording_recover imports mcap_ros2, whose DeprecationWarning reached stderr before the filter.
    for step in (["build"], ["test", "--pytest-args", "test/test_mecanum.py", "test/test_recording_recover.py"]):
        done = subprocess.run([colcon, *step, "--packages-select", "mobmanip_ros"], cwd=tmp_path, env=env,
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    output = done.stdout + done.stderr
    assert "--- stderr" not in output and "had stderr output" not in output, done.stdout[-3000:]
    summary = subprocess.run([colcon, "test-result", "--all"], cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=60)
    assert summary.returncode == 0 and " 0 errors, 0 failures" in summary.stdout, summary.stdout
    assert int(summary.stdout.split(" tests,")[0].split()[-1]) > 10, summary.stdout
