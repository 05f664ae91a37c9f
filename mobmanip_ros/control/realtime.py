"""Real-time scheduling of a node's process: SCHED_FIFO at the node's ``realtime_priority``.

Under the normal scheduler a node that wakes for a CAN frame waits behind whatever else the cores are
running; with five processes on two cores that wait is what makes control cycles late. Measured with the
stack at 250 Hz (bench_realtime): late cycles 1.65 % -> 0.18 %, feedback -> torque p99 2.65 -> 1.35 ms.
ros2_control's controller manager does the same for its update thread (its ``thread_priority``, 50).

Every thread of the process gets the policy (the DDS threads deliver the messages the node waits for), and
threads started later inherit it. Without the right (CAP_SYS_NICE, or ``rtprio`` in
/etc/security/limits.conf) the request is refused: the node says so once and runs under the normal scheduler.

A FIFO thread that spins takes its core from every normal process, the planner and a user's perception nodes
included. The kernel's RT throttling cannot be relied on for this: this machine has it off
(``sched_rt_runtime_us`` = ``sched_rt_period_us``), and a FIFO busy loop pinned to a core beside a normal one
took 93 % of it and left the normal one 3.4 % (issue 24 item 4). So a process under SCHED_FIFO bounds itself:
- a runaway guard thread, one priority above the process's, wakes every ``RUNAWAY_WINDOW`` s. If the process
  used more than ``RUNAWAY_SHARE`` of a core over that window (the stack's busiest process uses about a third
  of one here), every thread leaves SCHED_FIFO for the normal scheduler, where it shares the cores fairly.
  ``demotion()`` says why, for the node's diagnostics. RLIMIT_RTTIME's SIGXCPU cannot do this job for Python
  (measured: a spinning worker thread ran 5 s without one): a spinning thread hands the GIL over every 5 ms
  when another thread wants it, and that handover is a blocking call, which resets the kernel's count;
- RLIMIT_RTTIME at ``KILL_LIMIT`` is the backstop for a thread that spins inside C code while holding the GIL,
  where the guard cannot run: the kernel kills the process, and its drives stop by their watchdog.
"""
from __future__ import annotations

import os
import pwd
import resource
import threading
import time

RUNAWAY_WINDOW = 1.0
"""s over which the runaway guard measures the process's CPU."""
RUNAWAY_SHARE = 0.9
"""Share of one core over a window above which the process leaves SCHED_FIFO."""
KILL_LIMIT = 1.0
"""s of CPU a real-time thread may use without a blocking call before the kernel kills the process."""
MAX_PRIORITY = 99
"""SCHED_FIFO's highest priority on Linux."""
_demoted = ""
"""Why this process left SCHED_FIFO on its own, if it did."""


def use_fifo(priority: int) -> tuple[bool, str]:
    """Every thread of this process to SCHED_FIFO ``priority`` under a runaway guard, or back to the normal
    scheduler for 0.

    Returns whether it is in effect and a sentence saying what was done or why it was refused."""
    _RunawayGuard.stop()
    tasks = os.listdir("/proc/self/task")
    try:
        _set_all(tasks, priority)
    except OSError as exc:
        _set_all(tasks, 0)      # all or nothing: a half real-time process would invert its own priorities
        return False, (f"SCHED_FIFO {priority} refused ({exc.strerror}): running under the normal scheduler. "
                       + remedy(priority))
    if not priority:
        return True, "normal scheduler"
    resource.setrlimit(resource.RLIMIT_RTTIME, (int(KILL_LIMIT * 1e6), int(KILL_LIMIT * 1e6)))
    _RunawayGuard.start(priority)
    return True, (f"SCHED_FIFO {priority} on {len(tasks)} threads, left above {RUNAWAY_SHARE:.0%} of a core "
                  f"over {RUNAWAY_WINDOW:g} s")


def demotion() -> str:
    """Why the process left SCHED_FIFO by itself (its runaway guard), or ""."""
    return _demoted


class _RunawayGuard:
    """The process's one runaway guard thread (see the module's docstring)."""

    _thread: threading.Thread | None = None
    _stopping = threading.Event()

    @classmethod
    def start(cls, priority: int) -> None:
        cls._stopping = threading.Event()
        cls._thread = threading.Thread(target=cls._run, args=(min(priority + 1, MAX_PRIORITY), cls._stopping),
                                       name="runaway guard", daemon=True)
        cls._thread.start()

    @classmethod
    def stop(cls) -> None:
        if cls._thread is not None and cls._thread is not threading.current_thread():
            cls._stopping.set()
            cls._thread.join()
        cls._thread = None

    @staticmethod
    def _run(priority: int, stopping: threading.Event) -> None:
        global _demoted
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))   # this thread only
        cpu, wall = time.process_time(), time.monotonic()
        while not stopping.wait(RUNAWAY_WINDOW):
            share = (time.process_time() - cpu) / (time.monotonic() - wall)
            cpu, wall = time.process_time(), time.monotonic()
            if share > RUNAWAY_SHARE:
                _set_all(os.listdir("/proc/self/task"), 0)
                _demoted = (f"left SCHED_FIFO: the process used {share:.0%} of a core over {RUNAWAY_WINDOW:g} s "
                            f"(a runaway thread; the bound is {RUNAWAY_SHARE:.0%}), now under the normal scheduler "
                            "until it restarts")
                return


def remedy(priority: int) -> str:
    """What grants this process's user SCHED_FIFO ``priority``: the exact lines, with the limit it has now."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    try:
        user = pwd.getpwuid(os.getuid()).pw_name
    except KeyError:
        user = str(os.getuid())
    return (f"Its RLIMIT_RTPRIO is {soft}. To allow it: '{user} - rtprio {priority}' in "
            "/etc/security/limits.d/99-mobmanip.conf, then log in again; or, run from a systemd unit, "
            f"LimitRTPRIO={priority} in its [Service] section; or realtime_priority 0 to mean the normal scheduler")


def _set_all(tasks: list[str], priority: int) -> None:
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    for tid in tasks:
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
        except ProcessLookupError:      # a thread that ended meanwhile
            continue
