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
        assert policies(os.getpid()) == {(os.SCHED_FIFO, 20)}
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
            expected = (os.SCHED_FIFO, priority) if priority else (os.SCHED_OTHER, 0)
            assert policies(pid) == {expected}
            if priority:
                assert f"SCHED_FIFO {priority} on" in log.read_text()
    finally:
        realtime.use_fifo(0)
