"""control/periodic.PeriodicThread: a drift-free schedule, stalls skipped rather than run in a burst, errors reported
and survived, stop waits for the running callback."""
from __future__ import annotations

import threading
import time

import pytest

from mobmanip_ros.control.periodic import PeriodicThread

PERIOD = 0.01


def test_deadlines_do_not_drift_with_the_callbacks_duration() -> None:
    calls: list[float] = []

    def slow() -> None:
        calls.append(time.monotonic())
        time.sleep(0.6 * PERIOD)      # a sleep-after-work loop would run at 1 / 1.6 periods

    loop = PeriodicThread(PERIOD, slow, pytest.fail, "test")
    loop.start()
    time.sleep(60 * PERIOD)
    loop.stop()
    span = calls[-1] - calls[0]
    assert (len(calls) - 1) * PERIOD == pytest.approx(span, rel=0.1)


def test_a_stall_skips_the_missed_deadlines() -> None:
    calls: list[float] = []

    def stalls_once() -> None:
        calls.append(time.monotonic())
        if len(calls) == 3:
            time.sleep(10 * PERIOD)

    loop = PeriodicThread(PERIOD, stalls_once, pytest.fail, "test")
    loop.start()
    time.sleep(20 * PERIOD)
    loop.stop()
    gaps = [b - a for a, b in zip(calls, calls[1:], strict=False)]
    after = gaps[3:]
    assert after and min(after) >= 0.5 * PERIOD, f"a burst after the stall: {after}"


def test_an_error_is_reported_and_the_loop_goes_on() -> None:
    errors: list[Exception] = []
    count = [0]

    def fails_twice() -> None:
        count[0] += 1
        if count[0] <= 2:
            raise RuntimeError(f"failure {count[0]}")

    loop = PeriodicThread(PERIOD, fails_twice, errors.append, "test")
    loop.start()
    time.sleep(10 * PERIOD)
    loop.stop()
    assert [str(e) for e in errors] == ["failure 1", "failure 2"] and count[0] > 4


def test_stop_waits_for_the_running_callback_and_nothing_runs_after() -> None:
    running, finished, calls = threading.Event(), threading.Event(), [0]

    def long_callback() -> None:
        calls[0] += 1
        running.set()
        time.sleep(5 * PERIOD)
        finished.set()

    loop = PeriodicThread(PERIOD, long_callback, pytest.fail, "test")
    loop.start()
    assert running.wait(1.0)
    loop.stop()
    assert finished.is_set()
    count = calls[0]
    time.sleep(5 * PERIOD)
    assert calls[0] == count


def test_refuses_a_period_that_is_not_positive() -> None:
    with pytest.raises(ValueError, match="period"):
        PeriodicThread(0.0, lambda: None, pytest.fail, "test")
