"""A refused SCHED_FIFO says exactly what grants it (issue 24 item 3): the user's rtprio line, the systemd unit's
LimitRTPRIO, the limit in force; the process is left wholly under the normal scheduler."""
from __future__ import annotations

import os
import pwd
import resource

from mobmanip_ros.control import realtime


def test_a_refusal_names_the_remedy_and_leaves_every_thread_normal(monkeypatch) -> None:
    calls: list[tuple[int, int]] = []

    def refuse(tid: int, policy: int, param: os.sched_param) -> None:
        calls.append((policy, param.sched_priority))
        if policy == os.SCHED_FIFO:
            raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    in_effect, said = realtime.use_fifo(55)
    assert not in_effect
    user = pwd.getpwuid(os.getuid()).pw_name
    assert f"'{user} - rtprio 56' in /etc/security/limits.d/" in said     # 56: the runaway guard's, one above
    assert "LimitRTPRIO=56" in said and "realtime_priority 0" in said
    assert f"RLIMIT_RTPRIO is {resource.getrlimit(resource.RLIMIT_RTPRIO)[0]}" in said
    assert "Operation not permitted" in said
    # All or nothing: after the refused request every thread was set back to the normal scheduler.
    assert calls[0] == (os.SCHED_FIFO, 55) and calls[-1] == (os.SCHED_OTHER, 0)
    assert all(policy == os.SCHED_OTHER for policy, _ in calls[1:])
