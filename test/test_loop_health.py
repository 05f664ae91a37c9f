"""LoopMonitor against loops whose timing is known by construction."""
from __future__ import annotations

import pytest

from mobmanip_ros.control.loop_health import LoopMonitor


def run(monitor: LoopMonitor, times: list[float]) -> None:
    for t in times:
        monitor.tick(t)


def test_a_regular_loop_keeps_its_rate() -> None:
    m = LoopMonitor(250.0)
    m.report(0.0)
    run(m, [i * 0.004 for i in range(1, 251)])
    r = m.report(1.0)
    assert r.achieved_rate == pytest.approx(250.0)
    assert r.late_cycles == 0 and r.worst_gap == pytest.approx(0.004)
    assert not r.missing


def test_an_82_hz_loop_configured_for_100_hz_is_reported_missing() -> None:
    m = LoopMonitor(100.0)
    m.report(0.0)
    period = 1.0 / 82.0
    run(m, [i * period for i in range(1, 83)])
    r = m.report(82 * period)
    assert r.achieved_rate == pytest.approx(82.0)
    assert r.missing


def test_one_stall_counts_as_one_late_cycle_and_the_worst_gap() -> None:
    m = LoopMonitor(100.0)
    m.report(0.0)
    times = [i * 0.01 for i in range(1, 50)] + [0.49 + 0.05] + [0.54 + i * 0.01 for i in range(1, 47)]
    run(m, times)
    r = m.report(times[-1])
    assert r.late_cycles == 1
    assert r.worst_gap == pytest.approx(0.05)
    assert r.missing  # 1 late cycle of 96 is over 1 %


def test_a_loop_that_stopped_reports_zero_rate_and_the_gap_so_far() -> None:
    m = LoopMonitor(50.0)
    m.report(0.0)
    m.tick(0.02)
    r = m.report(2.0)
    assert r.cycles == 1 and r.worst_gap == pytest.approx(1.98)
    assert r.missing


def test_rate_must_be_positive() -> None:
    with pytest.raises(ValueError):
        LoopMonitor(0.0)
