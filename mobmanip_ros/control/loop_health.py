"""Loop health of a periodic node: achieved rate, late cycles, worst gap (for ``/diagnostics``).

A node calls ``tick()`` once per cycle of its loop (a control cycle, a complete
feedback sample) and ``report()`` when it publishes diagnostics: the figures
cover the cycles since the previous report. A cycle is late when it comes more
than ``late_factor`` periods after the one before. The loop misses its rate
(``LoopReport.missing``) when it achieves less than ``min_rate_fraction`` of
its rate or more than ``max_late_fraction`` of its cycles are late.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

LATE_FACTOR = 1.5
MIN_RATE_FRACTION = 0.95
MAX_LATE_FRACTION = 0.01


@dataclass(frozen=True)
class LoopReport:
    rate: float            # Hz, configured
    achieved_rate: float   # Hz, cycles / time since the previous report
    cycles: int
    late_cycles: int
    worst_gap: float       # s, longest time between two cycles (or since the last one)

    @property
    def missing(self) -> bool:
        """True when the loop did not keep its rate over the report's window."""
        return (self.achieved_rate < MIN_RATE_FRACTION * self.rate
                or self.late_cycles > MAX_LATE_FRACTION * max(self.cycles, 1))

    def values(self) -> dict[str, str]:
        """Key/values for a DiagnosticStatus."""
        return {"rate_hz": f"{self.rate:.1f}", "achieved_rate_hz": f"{self.achieved_rate:.1f}",
                "cycles": str(self.cycles), "late_cycles": str(self.late_cycles),
                "worst_gap_ms": f"{self.worst_gap * 1e3:.2f}"}

    def summary(self) -> str:
        return (f"loop at {self.achieved_rate:.1f} of {self.rate:.1f} Hz, {self.late_cycles} late cycles, "
                f"worst gap {self.worst_gap * 1e3:.1f} ms")


class LoopMonitor:
    """Counts the cycles of one loop between reports. Thread-safe enough for one ticking thread and one reader
    (the counters are replaced, never mutated, by ``report``)."""

    def __init__(self, rate: float, late_factor: float = LATE_FACTOR) -> None:
        if not rate > 0:
            raise ValueError(f"loop rate must be > 0, got {rate}")
        self.rate = rate
        self._late_gap = late_factor / rate
        now = time.monotonic()
        self._window_start = now
        self._last: float | None = None
        self._cycles = 0
        self._late = 0
        self._worst = 0.0

    def tick(self, now: float | None = None) -> None:
        """One cycle of the loop ran at ``now`` (monotonic s)."""
        now = time.monotonic() if now is None else now
        if self._last is not None:
            gap = now - self._last
            if gap > self._late_gap:
                self._late += 1
            if gap > self._worst:
                self._worst = gap
        self._last = now
        self._cycles += 1

    def report(self, now: float | None = None) -> LoopReport:
        """The figures since the previous report; starts a new window."""
        now = time.monotonic() if now is None else now
        elapsed = max(now - self._window_start, 1e-9)
        since_last = now - self._last if self._last is not None else elapsed
        report = LoopReport(self.rate, self._cycles / elapsed, self._cycles, self._late, max(self._worst, since_last))
        self._window_start, self._cycles, self._late, self._worst = now, 0, 0, 0.0
        return report
