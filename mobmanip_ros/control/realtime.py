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
- a runaway guard thread, one priority above the process's (where RLIMIT_RTPRIO allows; else at it), wakes
  every ``RUNAWAY_WINDOW`` s. If one thread used more than ``RUNAWAY_SHARE`` of a core in ``RUNAWAY_WINDOWS``
  windows in a row (the stack's busiest process uses about a third of one here), every thread leaves
  SCHED_FIFO for the normal scheduler, where it shares the cores fairly. Per thread, not per process: a
  composition of several nodes in one process may use more than a core in all without any one running away.
  ``demotion()`` says why, for the node's diagnostics. RLIMIT_RTTIME's SIGXCPU cannot do this job for Python
  (measured: a spinning worker thread ran 5 s without one): a spinning thread hands the GIL over every 5 ms
  when another thread wants it, and that handover is a blocking call, which resets the kernel's count;
- RLIMIT_RTTIME at ``KILL_LIMIT`` (or a lower limit already set) is the backstop for a thread that spins
  inside C code while holding the GIL, where the guard cannot run: the kernel kills the process, and its
  drives stop by their watchdog.
"""
from __future__ import annotations

import atexit
import os
import pwd
import resource
import threading
import time
from pathlib import Path

RUNAWAY_WINDOW = 1.0
"""s over which the runaway guard measures each thread's CPU."""
RUNAWAY_SHARE = 0.9
"""Share of one core a single thread may use over a window."""
RUNAWAY_WINDOWS = 3
"""Windows in a row over ``RUNAWAY_SHARE`` after which the process leaves SCHED_FIFO (a burst is not a runaway)."""
KILL_LIMIT = 5.0
"""s of CPU a real-time thread may use without a blocking call before the kernel kills the process: past the
guard's ``RUNAWAY_WINDOWS`` windows, so that it is the backstop, never the first answer."""
MAX_PRIORITY = 99
"""SCHED_FIFO's highest priority on Linux."""
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")
_lock = threading.Lock()
_demoted = ""
"""Why this process left SCHED_FIFO on its own, if it did (since its last ``use_fifo``)."""


def use_fifo(priority: int) -> tuple[bool, str]:
    """Every thread of this process to SCHED_FIFO ``priority`` under a runaway guard, or back to the normal
    scheduler for 0.

    Returns whether it is in effect and a sentence saying what was done or why it was refused."""
    global _demoted
    with _lock:
        _RunawayGuard.stop()
        _demoted = ""
        tasks = os.listdir("/proc/self/task")
        try:
            _set_all(tasks, priority)
        except OSError as exc:
            _set_all(tasks, 0)      # all or nothing: a half real-time process would invert its own priorities
            return False, (f"SCHED_FIFO {priority} refused ({exc.strerror}): running under the normal scheduler. "
                           + remedy(priority))
        if not priority:
            return True, "normal scheduler"
        kill = _limit_rttime()
        return True, f"SCHED_FIFO {priority} on {len(tasks)} threads; {kill}; {_RunawayGuard.start(priority)}"


def demotion() -> str:
    """Why the process left SCHED_FIFO by itself (its runaway guard), or ""."""
    return _demoted


def _limit_rttime() -> str:
    """RLIMIT_RTTIME at ``KILL_LIMIT`` (or the lower limit already in place); what is in effect."""
    wanted = int(KILL_LIMIT * 1e6)
    soft, hard = resource.getrlimit(resource.RLIMIT_RTTIME)
    limit = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
    if soft != resource.RLIM_INFINITY and soft <= limit:
        return f"killed after {soft / 1e6:g} s of CPU without blocking (RLIMIT_RTTIME as set)"
    try:
        resource.setrlimit(resource.RLIMIT_RTTIME, (limit, limit))
    except (ValueError, OSError) as exc:
        return f"RLIMIT_RTTIME not set ({exc})"
    return f"killed after {limit / 1e6:g} s of CPU without blocking"


class _RunawayGuard:
    """The process's one runaway guard thread (see the module's docstring); used under ``_lock``."""

    _thread: threading.Thread | None = None
    _stopping = threading.Event()

    @classmethod
    def start(cls, priority: int) -> str:
        """Start it one priority above ``priority`` where RLIMIT_RTPRIO allows, else at ``priority``; what it
        runs at, once it does."""
        cls._stopping, started, placed = threading.Event(), threading.Event(), []
        cls._thread = threading.Thread(target=cls._run, args=(priority, cls._stopping, started, placed),
                                       name="runaway guard", daemon=True)
        cls._thread.start()
        started.wait()
        atexit.register(cls.stop)   # ended before the interpreter finalizes, not left as a daemon thread in it
        return placed[0]

    @classmethod
    def stop(cls) -> None:
        atexit.unregister(cls.stop)
        if cls._thread is not None and cls._thread is not threading.current_thread():
            cls._stopping.set()
            cls._thread.join()
        cls._thread = None

    @staticmethod
    def _run(priority: int, stopping: threading.Event, started: threading.Event, placed: list[str]) -> None:
        try:
            above = min(priority + 1, MAX_PRIORITY)
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(above))   # this thread only
                placed.append(f"runaway guard at {above}")
            except OSError:     # an rtprio limit of exactly ``priority``: it stays at the process's
                placed.append(f"runaway guard at {priority} (rtprio {above} would put it above the process)")
        finally:
            started.set()
        _RunawayGuard._watch(stopping)

    @staticmethod
    def _watch(stopping: threading.Event) -> None:
        """Every window, each thread's CPU; ``RUNAWAY_WINDOWS`` in a row over the bound by one thread: demote."""
        global _demoted
        before, over = _thread_cpu(), {}
        wall = time.monotonic()
        while not stopping.wait(RUNAWAY_WINDOW):
            now, elapsed = _thread_cpu(), time.monotonic() - wall
            wall = time.monotonic()
            shares = {tid: (used - before.get(tid, used)) / elapsed for tid, used in now.items()}
            over = {tid: over.get(tid, 0) + 1 for tid, share in shares.items() if share > RUNAWAY_SHARE}
            before = now
            runaway = next((tid for tid, count in over.items() if count >= RUNAWAY_WINDOWS), None)
            if runaway is not None:    # (not under _lock: use_fifo holds it while it joins this thread)
                _set_all(os.listdir("/proc/self/task"), 0)
                _demoted = (f"left SCHED_FIFO: thread {runaway} used {shares[runaway]:.0%} of a core for "
                            f"{RUNAWAY_WINDOWS} windows of {RUNAWAY_WINDOW:g} s (a runaway; the bound is "
                            f"{RUNAWAY_SHARE:.0%}), now under the normal scheduler until use_fifo again")
                return


def task_cpu_seconds(stat: str) -> float:
    """s of CPU (user + system) a task has used, from its /proc ``stat`` file (``/proc/<pid>/stat`` for a process,
    ``/proc/<pid>/task/<tid>/stat`` for a thread)."""
    fields = Path(stat).read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICKS


def _thread_cpu() -> dict[int, float]:
    """Per thread of this process, its CPU so far (s)."""
    used = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            used[int(tid)] = task_cpu_seconds(f"/proc/self/task/{tid}/stat")
        except OSError:            # a thread that ended meanwhile
            continue
    return used


def remedy(priority: int) -> str:
    """What grants this process's user SCHED_FIFO ``priority`` and its runaway guard one above: the exact lines,
    with the limit it has now."""
    soft, _ = resource.getrlimit(resource.RLIMIT_RTPRIO)
    try:
        user = pwd.getpwuid(os.getuid()).pw_name
    except KeyError:
        user = str(os.getuid())
    above = min(priority + 1, MAX_PRIORITY)       # one above: its runaway guard's
    return (f"Its RLIMIT_RTPRIO is {soft}. To allow it: '{user} - rtprio {above}' in "
            "/etc/security/limits.d/99-mobmanip.conf, then log in again; or, run from a systemd unit, "
            f"LimitRTPRIO={above} in its [Service] section; or realtime_priority 0 to mean the normal scheduler")


def _set_all(tasks: list[str], priority: int) -> None:
    policy = os.SCHED_FIFO if priority else os.SCHED_OTHER
    for tid in tasks:
        try:
            os.sched_setscheduler(int(tid), policy, os.sched_param(priority))
        except ProcessLookupError:      # a thread that ended meanwhile
            continue
