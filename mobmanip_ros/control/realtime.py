"""Real-time scheduling of a node's process: SCHED_FIFO at the node's ``realtime_priority``.

Under the normal scheduler a node that wakes for a CAN frame waits behind whatever else the cores are
running; with five processes on two cores that wait is what makes control cycles late. Measured with the
stack at 250 Hz (bench_realtime): late cycles 1.65 % -> 0.18 %, feedback -> torque p99 2.65 -> 1.35 ms.
ros2_control's controller manager does the same for its update thread (its ``thread_priority``, 50).

Every thread of the process gets the policy (the DDS threads deliver the messages the node waits for), and
threads started later inherit it. The loops of these nodes block on their bus, a timer or the executor's
wait set, so a FIFO thread never spins; the kernel's RT throttling (95 % by default) is the backstop.
Without the right (CAP_SYS_NICE, or ``rtprio`` in /etc/security/limits.conf) the request is refused: the
node says so once and runs under the normal scheduler.
"""
from __future__ import annotations

import os
import pwd
import resource


def use_fifo(priority: int) -> tuple[bool, str]:
    """Every thread of this process to SCHED_FIFO ``priority``, or back to the normal scheduler for 0.

    Returns whether it is in effect and a sentence saying what was done or why it was refused."""
    tasks = os.listdir("/proc/self/task")
    try:
        _set_all(tasks, priority)
    except OSError as exc:
        _set_all(tasks, 0)      # all or nothing: a half real-time process would invert its own priorities
        return False, (f"SCHED_FIFO {priority} refused ({exc.strerror}): running under the normal scheduler. "
                       + remedy(priority))
    return True, f"SCHED_FIFO {priority} on {len(tasks)} threads" if priority else "normal scheduler"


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
