"""A fixed-rate loop on a thread of its own, for work that is the hardware's clock rather than a ROS callback.

An rclpy timer costs two wake-ups per period here (the executor's timer thread, then the executor) and
about 0.1 ms of executor overhead; a thread that sleeps to its next deadline costs one. The schedule is
drift-free (deadlines at ``start + k * period``); after a stall longer than a period the missed
deadlines are skipped, as rclpy's timers skip them, instead of being run in a burst.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable


class PeriodicThread:
    """Calls ``callback()`` every ``period`` s from ``start()`` until ``stop()``; ``on_error(exc)`` gets what it
    raises (the loop carries on)."""

    def __init__(self, period: float, callback: Callable[[], None], on_error: Callable[[Exception], None],
                 name: str) -> None:
        if not period > 0:
            raise ValueError(f"period must be positive, got {period}")
        self.period = period
        self._callback, self._on_error = callback, on_error
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        due = time.monotonic()
        while True:
            due += self.period
            now = time.monotonic()
            if due < now:      # stalled: the next deadline from now
                due += self.period * ((now - due) // self.period + 1)
            if self._stopped.wait(due - now):
                return
            try:
                self._callback()
            except Exception as exc:  # noqa: BLE001 - the loop must survive its callback
                try:
                    self._on_error(exc)
                except Exception:  # noqa: BLE001 - and a failing error handler
                    pass

    def stop(self, timeout: float = 1.0) -> None:
        """Stop and wait for a running callback to finish (not from the callback itself)."""
        self._stopped.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
