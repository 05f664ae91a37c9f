"""/whole_body/status: its level follows the node's state (stale measurements, a recent rejection, the loop's
health) instead of the text of the last event, and comes back to OK when the cause is gone."""
from __future__ import annotations

import time

import pytest
from std_msgs.msg import Empty
from test_task_arbitration_harness import pose_msg, running, status, value

from mobmanip_ros.ros import diagnostics

pytestmark = pytest.mark.live

# 100 cycles per status window: one cycle late by a load spike on the shared machine is within the loop's
# allowance (control/loop_health), so a healthy node reports OK.
RATES = {"control_rate": 100.0, "status_rate": 1.0}


def wait_level(g, level: bytes, timeout: float, what: str) -> None:
    g.wait_for(lambda: status(g).level == level, timeout, what)


def test_stale_measurement_is_stale_while_it_lasts_and_ok_after(robot_config) -> None:
    with running(robot_config, status_rate=10.0) as (g, state, _):
        wait_level(g, diagnostics.OK, 5.0, "OK with fresh state")
        state.paused.set()
        g.wait_for(lambda: value(g, "measured_state") == "stale", 2.0, "the state to go stale")
        assert status(g).level == diagnostics.STALE and "measured state stale" in status(g).message
        state.paused.clear()
        g.wait_for(lambda: value(g, "measured_state") == "fresh", 2.0, "the state to be fresh again")
        assert "measured state stale" not in status(g).message
        assert "fresh again" in status(g).message
        wait_level(g, diagnostics.OK, 5.0, "OK again after the recovery")


def test_a_rejection_warns_for_rejection_warn_time_then_is_only_shown(robot_config) -> None:
    warn_time = 1.5
    with running(robot_config, rejection_warn_time=warn_time, status_rate=10.0) as (g, _, send):
        wait_level(g, diagnostics.OK, 5.0, "OK before the rejection")
        s = send.and_wait("/whole_body/goal", pose_msg(g, [1.0, 0.0, 0.8], frame="map"))
        t_rejected = time.monotonic()
        assert s.level == diagnostics.WARN and "frame 'map'" in s.message
        wait_level(g, diagnostics.OK, warn_time + 3.0, "OK once the rejection is old")
        assert time.monotonic() - t_rejected >= warn_time - 0.15, "the warning must last rejection_warn_time"
        assert "frame 'map'" in value(g, "last_rejection") and "frame 'map'" in status(g).message


def test_a_stalled_loop_is_reported_with_its_gap(robot_config) -> None:
    """Block the executor the node shares with the probe for ``stall`` s: the planner's timer misses its cycles,
    so the status warns with the loop's figures (the worst gap at least the stall), then recovers."""
    stall = 0.25
    with running(robot_config, **RATES) as (g, _, send):
        wait_level(g, diagnostics.OK, 8.0, "OK with a healthy loop")
        g.probe.create_subscription(Empty, "/test/stall", lambda _msg: time.sleep(stall), 10)
        t0 = time.monotonic()
        send.publish("/test/stall", Empty())
        g.wait_for(lambda: any(float(diagnostics.value(a.status[0], "worst_gap_ms")) >= 1e3 * stall * 0.95
                               for a in g.probe.since("/whole_body/status", t0)), 5.0, "the gap in the status")
        reported = [a.status[0] for a in g.probe.since("/whole_body/status", t0)
                    if float(diagnostics.value(a.status[0], "worst_gap_ms")) >= 1e3 * stall * 0.95][0]
        assert reported.level == diagnostics.WARN and "loop at" in reported.message
        assert int(diagnostics.value(reported, "late_cycles")) >= 1
        assert float(diagnostics.value(reported, "rate_hz")) == RATES["control_rate"]
        wait_level(g, diagnostics.OK, 8.0, "OK once the loop keeps its rate again")
