"""A bad start of a real executable: exit code 2 and one ``error:`` line naming the cause, no traceback."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.needs_ros
ROOT = Path(__file__).resolve().parents[1]
CASES = {
    "bad range": ("hybrid_controller", ["-p", "can_interface:=virtual", "-p", "smc.alpha:=-1.0"], "smc.alpha = -1.0"),
    "NaN list element": ("wheel_odometry", ["-p", "can_interface:=virtual", "-p", "initial_pose:=[.nan, 0.0, 0.0]"],
                         "initial_pose = [nan, 0.0, 0.0]"),
    "inf list element in sim": ("sim", ["-p", "task_arbitration:posture:=[.inf, 0.0, 0.0, 0.0, 0.0, 0.0]"],
                                "posture = [inf,"),
    "inf list element in sim --one-process": ("sim --one-process",
                                              ["-p", "task_arbitration:posture:=[.inf, 0.0, 0.0, 0.0, 0.0, 0.0]"],
                                              "posture = [inf,"),
    "stale detection slower than the drives' watchdog": ("hybrid_controller", ["-p", "can_interface:=virtual",
                                                                             "-p", "max_state_age:=0.2"],
                                                         "command_timeout"),
    "renamed parameter": ("hybrid_controller", ["-p", "can_interface:=virtual", "-p", "kp:=39.0"], "smc.kp"),
    "wrong type": ("hybrid_controller", ["-p", "can_interface:=virtual", "-p", "smc.alpha:=fast"],
                   "smc.alpha = 'fast'"),
    "missing params file": ("hybrid_controller", ["--params-file", "{tmp}/absent.yaml"], "absent.yaml"),
    "malformed params file": ("sim", ["--params-file", "{tmp}/malformed.yaml"], "malformed.yaml"),
    "malformed params file, one process": ("sim --one-process", ["--params-file", "{tmp}/malformed.yaml"],
                                           "malformed.yaml"),
    "malformed robot config": ("arm_joint_state", ["-p", "can_interface:=virtual",
                                                   "-p", "robot_config:={tmp}/malformed.yaml"], "malformed.yaml"),
    "unknown can_interface": ("arm_joint_state", ["-p", "can_interface:=nosuch"], "nosuch"),
    "refused can_interface": ("arm_joint_state", ["-p", "can_interface:=udp_multicast"], "udp_multicast"),
    "absent socketcan channel": ("arm_joint_state", ["-p", "can_interface:=socketcan",
                                                     "-p", "arm_bus_channel:=nocan9"], "CAN bus"),
    "unknown positional argument": ("sim", None, "foo"),
    "unknown positional argument, one process": ("sim --one-process", None, "foo"),
}


@pytest.mark.parametrize("case", CASES)
def test_bad_start_is_one_error_line_and_exit_code_2(tmp_path: Path, case: str) -> None:
    executable, ros_args, cause = CASES[case]
    (tmp_path / "malformed.yaml").write_text("sim:\n  ros__parameters: [unclosed\n")
    args = ["foo"] if ros_args is None else ["--ros-args", *(a.format(tmp=tmp_path) for a in ros_args)]
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": str(90 + os.getpid() % 30),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    module, *options = executable.split()
    done = subprocess.run([sys.executable, "-m", f"mobmanip_ros.nodes.{module}", *options, *args], env=env,
                          cwd=tmp_path, capture_output=True, text=True, timeout=60)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2, done.stderr
    assert "Traceback" not in done.stderr, done.stderr
    assert lines[-1].startswith("error: ") and cause in lines[-1], done.stderr
    assert sum(line.startswith("error: ") for line in lines) == 1, done.stderr
