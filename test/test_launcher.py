"""The process launcher: nodes as separate OS processes started as ``ros2 run`` starts them, no orphans."""
from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from mobmanip_ros.ros.graph import RosGraph
from mobmanip_ros.ros.launcher import NodeCommand, NodeProcesses, wait_while_alive

pytestmark = pytest.mark.live

ROOT = Path(__file__).resolve().parents[1]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    state = Path(f"/proc/{pid}/stat").read_text().split()[2] if Path(f"/proc/{pid}/stat").exists() else "X"
    return state not in ("Z", "X")


def test_a_child_runs_the_console_scripts_own_main() -> None:
    """Every node the launcher can start is a console script of setup.py with the same ``main``."""
    scripts = dict(re.findall(r'"(\w+) = (mobmanip_ros\.nodes\.\w+):main"', (ROOT / "setup.py").read_text()))
    for name in ("fake_hardware", "wheel_odometry", "arm_joint_state", "task_arbitration", "hybrid_controller",
                 "bag_recorder"):
        assert scripts[name] == f"mobmanip_ros.nodes.{name}"
        assert f"from mobmanip_ros.nodes.{name} import main; main()" in NodeCommand(name).argv(os.getpid())[2]


def test_a_node_process_publishes_and_a_dead_one_is_named(tmp_path) -> None:
    with RosGraph([]) as g:
        g.probe.record("/whole_body/status", DiagnosticArray)
        env = {**os.environ, "ROS_DOMAIN_ID": str(g.domain_id)}
        command = NodeCommand("task_arbitration", ("-p", "status_rate:=20.0", "-p", "controller_tracking_topic:=''"))
        with NodeProcesses([command], env, str(tmp_path)) as processes:
            g.wait_for(lambda: g.probe.latest("/whole_body/status") is not None, 20.0, "the node's status")
            os.kill(processes.pids()["task_arbitration"], signal.SIGKILL)
            dead = wait_while_alive(processes, 5.0)
            assert [(d.name, d.returncode) for d in dead] == [("task_arbitration", -signal.SIGKILL)]


def test_sigint_stops_every_child_with_exit_code_0(tmp_path) -> None:
    with RosGraph([]) as g:
        env = {**os.environ, "ROS_DOMAIN_ID": str(g.domain_id)}
        processes = NodeProcesses([NodeCommand("task_arbitration")], env, str(tmp_path))
        processes.start()
        time.sleep(3.0)
        assert not processes.dead()
        exited = processes.stop()
        assert [(e.name, e.returncode) for e in exited] == [("task_arbitration", 0)]
        assert "Traceback" not in (tmp_path / "task_arbitration.log").read_text()


def test_a_killed_launcher_leaves_no_orphan(tmp_path) -> None:
    """SIGKILL of the launcher itself: the kernel sends its children SIGTERM (PR_SET_PDEATHSIG)."""
    script = tmp_path / "launch.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(ROOT)!r})
        from mobmanip_ros.ros.launcher import NodeCommand, NodeProcesses
        p = NodeProcesses([NodeCommand("task_arbitration")], log_dir={str(tmp_path)!r})
        p.start()
        print(p.pids()["task_arbitration"], flush=True)
        time.sleep(60)
    """))
    launcher = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True,
                                env={**os.environ, "ROS_DOMAIN_ID": "97"})
    child = int(launcher.stdout.readline())
    time.sleep(2.0)
    assert alive(child)
    launcher.kill()
    launcher.wait()
    deadline = time.monotonic() + 10.0
    while alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not alive(child), "the node outlived its launcher"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_launcher_that_calls_rclpy_is_told_of_a_signal_not_interrupted_by_it(signum) -> None:
    """``interrupt=False`` (run_until_signal, whose activation runs inside rclpy calls): a stop signal sets
    ``stop_requested`` and raises nothing, where an exception between two bytecodes once left an rclpy Future
    half made (a traceback at exit); the default still raises KeyboardInterrupt, and both put the handlers back."""
    before = signal.getsignal(signum)
    with NodeProcesses([], interrupt=False) as quiet:
        os.kill(os.getpid(), signum)
        time.sleep(0.05)                  # the handler runs at the next bytecode boundary
        assert quiet.stop_requested
    with pytest.raises(KeyboardInterrupt), NodeProcesses([]) as loud:
        os.kill(os.getpid(), signum)
        time.sleep(0.05)
    assert loud.stop_requested and signal.getsignal(signum) is before
