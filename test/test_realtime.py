"""Real-time scheduling (control/realtime.py): all of a process's threads or none, and a node process takes the
priority it is given, not its launcher's."""
from __future__ import annotations

import os
import threading
import time

import pytest

from mobmanip_ros.control import realtime
from mobmanip_ros.ros.launcher import NodeProcesses, stack_commands

pytestmark = pytest.mark.live


def policies(pid: int) -> set[tuple[int, int]]:
    """(policy, priority) of every thread of ``pid``."""
    out = set()
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            out.add((os.sched_getscheduler(int(tid)), os.sched_getparam(int(tid)).sched_priority))
        except ProcessLookupError:
            pass
    return out


def permitted() -> bool:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    except PermissionError:
        return False
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    return True


@pytest.fixture
def extra_thread():
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait, daemon=True)
    thread.start()
    yield thread
    stop.set()
    thread.join()


def test_a_refusal_part_way_leaves_every_thread_normal(monkeypatch, extra_thread) -> None:
    real, calls = os.sched_setscheduler, []

    def refuse_second(tid, policy, param):
        calls.append(policy)
        if policy == os.SCHED_FIFO and calls.count(os.SCHED_FIFO) == 2:
            raise PermissionError(1, "Operation not permitted")
        return real(tid, policy, param) if permitted_here else None

    permitted_here = permitted()
    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse_second)
    in_effect, what = realtime.use_fifo(20)
    monkeypatch.undo()
    assert not in_effect
    assert "refused" in what and "Operation not permitted" in what and "realtime_priority 0" in what
    assert policies(os.getpid()) == {(os.SCHED_OTHER, 0)}


@pytest.mark.skipif(not permitted(), reason="no CAP_SYS_NICE or rtprio limit here")
def test_every_thread_goes_fifo_and_back(extra_thread) -> None:
    try:
        in_effect, what = realtime.use_fifo(20)
        assert in_effect and what.startswith("SCHED_FIFO 20")
        assert policies(os.getpid()) == {(os.SCHED_FIFO, 20), (os.SCHED_FIFO, 21)}   # 21: the runaway guard
    finally:
        assert realtime.use_fifo(0) == (True, "normal scheduler")
    assert policies(os.getpid()) == {(os.SCHED_OTHER, 0)}


def has_dds_threads(pid: int) -> bool:
    """The node's middleware is up (so the launcher's prelude has run)."""
    names = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            names.append(open(f"/proc/{pid}/task/{tid}/comm").read())
        except FileNotFoundError:
            pass
    return any(n.startswith("dds.") for n in names)


@pytest.mark.skipif(not permitted(), reason="no CAP_SYS_NICE or rtprio limit here")
@pytest.mark.parametrize("priority", [0, 7])
def test_a_node_process_takes_its_own_priority_not_its_launchers(tmp_path, ros_domain, priority) -> None:
    """Launched from a SCHED_FIFO 30 parent: the node starts normal and ends with every thread at its own
    parameter (0: the normal scheduler)."""
    commands = stack_commands(nodes=["task_arbitration"], stack_params=(),
                              per_node={"task_arbitration": {"realtime_priority": priority}})
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain)}
    realtime.use_fifo(30)
    try:
        with NodeProcesses(commands, env, str(tmp_path)) as processes:
            pid = processes.pids()["task_arbitration"]
            log = tmp_path / "task_arbitration.log"
            deadline = time.monotonic() + 20
            while not (has_dds_threads(pid) and (priority == 0 or "scheduling:" in log.read_text())):
                assert not processes.dead() and time.monotonic() < deadline, log.read_text()
                time.sleep(0.05)
            expected = {(os.SCHED_FIFO, priority), (os.SCHED_FIFO, priority + 1)} if priority else {(os.SCHED_OTHER, 0)}
            assert policies(pid) == expected     # priority + 1: its runaway guard
            if priority:
                assert f"SCHED_FIFO {priority} on" in log.read_text()
    finally:
        realtime.use_fifo(0)


SPINNING_CHILD = """
import json, os, sys, threading, time
from mobmanip_ros.control import realtime

in_effect, what = realtime.use_fifo(10)
rest, duration = float(sys.argv[1]), float(sys.argv[2])   # s asleep after each ms of work; s in all
spent, stop = [0.0], threading.Event()

def worker():
    end = time.monotonic() + duration
    while time.monotonic() < end and not stop.is_set():
        busy = time.thread_time() + 0.001
        while time.thread_time() < busy:
            pass
        spent[0] = time.thread_time()
        if rest:
            time.sleep(rest)

thread = threading.Thread(target=worker, daemon=True)
thread.start()
while not realtime.demotion() and thread.is_alive():
    time.sleep(0.01)
policies = sorted({os.sched_getscheduler(int(t)) for t in os.listdir("/proc/self/task")})
stop.set()
thread.join()
print(json.dumps({"in_effect": in_effect, "what": what, "demotion": realtime.demotion(), "worker_cpu": spent[0],
                  "policies": policies}))
"""


def run_child(rest: float, duration: float) -> dict:
    import json
    import subprocess
    import sys
    result = subprocess.run([sys.executable, "-c", SPINNING_CHILD, str(rest), str(duration)], capture_output=True,
                            text=True, timeout=30)
    assert result.returncode == 0, f"exit {result.returncode} (-9: the kill limit): {result.stderr[-2000:]}"
    return json.loads(result.stdout)


@pytest.mark.skipif(not permitted(), reason="no CAP_SYS_NICE or rtprio limit here")
def test_a_fifo_thread_that_spins_makes_its_process_leave_fifo_within_a_window() -> None:
    """A worker thread that never blocks (a runaway loop; the main thread sleeps): after the runaway guard's
    ``RUNAWAY_WINDOWS`` windows over the bound every thread goes to the normal scheduler, the process says why,
    and the kernel's kill limit never fires (RLIMIT_RTTIME: the worker hands the GIL over, which resets its
    count)."""
    child = run_child(rest=0.0, duration=10.0)
    assert child["in_effect"] and "runaway guard at 11" in child["what"]
    assert f"killed after {realtime.KILL_LIMIT:g} s of CPU without blocking" in child["what"]
    assert "left SCHED_FIFO: thread" in child["demotion"]
    assert child["policies"] == [os.SCHED_OTHER]
    windows = realtime.RUNAWAY_WINDOWS * realtime.RUNAWAY_WINDOW
    assert windows - realtime.RUNAWAY_WINDOW < child["worker_cpu"] < windows + 1.5 * realtime.RUNAWAY_WINDOW


@pytest.mark.skipif(not permitted(), reason="no CAP_SYS_NICE or rtprio limit here")
def test_a_fifo_thread_that_blocks_every_period_keeps_fifo() -> None:
    """The nodes' shape, busier than any of them: 1 ms of work, then 0.5 ms of blocking wait, for longer than the
    guard's windows and the kill limit. Two thirds of a core is under the guard's bound, and more CPU in all
    than the kill limit does not reach it, since RLIMIT_RTTIME counts from the last blocking call."""
    child = run_child(rest=0.0005, duration=1.5 * realtime.KILL_LIMIT)
    assert child["demotion"] == "" and child["policies"] == [os.SCHED_FIFO]
    assert child["worker_cpu"] > realtime.KILL_LIMIT


def test_a_demotion_turns_the_nodes_scheduling_status_to_error_with_its_reason(monkeypatch) -> None:
    """What ``spin.schedule`` reports for a FIFO process: OK while in effect; ERROR, SCHED_OTHER and the guard's
    reason once the process left SCHED_FIFO (set here as the guard sets it)."""
    from diagnostic_msgs.msg import DiagnosticArray

    from mobmanip_ros.ros import diagnostics
    from mobmanip_ros.ros.graph import RosGraph
    from mobmanip_ros.ros.spin import report_scheduling

    def scheduling_status(g: RosGraph):
        name = diagnostics.task_name(g.probe, "scheduling")
        found = [s for _, arr in g.probe.messages["/diagnostics"] for s in arr.status if s.name == name]
        return found[-1] if found else None

    with RosGraph([]) as g:
        g.probe.record("/diagnostics", DiagnosticArray)
        report_scheduling(g.probe, 50, True, "SCHED_FIFO 50 on 9 threads")
        g.wait_for(lambda: (s := scheduling_status(g)) is not None and s.level == diagnostics.OK, 5.0, "an OK report")
        assert diagnostics.value(scheduling_status(g), "policy") == "SCHED_FIFO"
        reason = "left SCHED_FIFO: the process used 97 % of a core over 1 s"
        monkeypatch.setattr(realtime, "_demoted", reason)
        g.wait_for(lambda: scheduling_status(g).level == diagnostics.ERROR, 5.0, "the report of the demotion")
        status = scheduling_status(g)
        assert status.message == reason and diagnostics.value(status, "policy") == "SCHED_OTHER"
        assert diagnostics.value(status, "wanted_priority") == "50"
