"""The supervisor's view of time: stall-proof sample timing and the arming debounce (docs/safety.md).

Every time is seconds on the clock the feedback is stamped with.
"""
from __future__ import annotations

import numpy as np

SHORTEST_DT = 0.25
"""The law's dt is at least this share of a period (two samples closer than that are jitter, not time)."""
REARM_GAP_FACTOR = 2.0
"""A gap between samples over this many max_state_age restarts the re-arming count."""


class SampleTiming:
    """The law runs once per new arm sample, on the newest only: ``take`` gives its ``dt`` from the samples' own
    instants (bounded), counts the backlog it skipped, and notices a stall: a sample more than ``max_gap`` after
    the one before, or older than that when its cycle runs. ``stalled`` until ``resume_samples`` on-time samples
    have followed the last late one."""

    def __init__(self, period: float, max_gap: float, resume_samples: int) -> None:
        self.period, self.max_gap, self.resume_samples = period, max_gap, resume_samples
        self.on_time = resume_samples       # samples on time since the last late one
        self.late_by = 0.0                  # s: how late the last late sample was
        self.late_samples = 0
        self.dropped_samples = 0            # superseded before a cycle took them
        self._seen = float("nan")           # the stamp of the newest sample taken
        self._taken = 0                     # samples completed when the last one was taken

    def is_new(self, stamp: float) -> bool:
        return stamp != self._seen

    def take(self, stamp: float, completed: int, now: float, longest_dt: float) -> float:
        """The law's dt for the new sample ``stamp`` (``completed`` samples so far), within
        [SHORTEST_DT period, min(max_gap, max(longest_dt, period))]."""
        self.dropped_samples += max(completed - self._taken - 1, 0)
        self._taken = completed
        gap, self._seen = stamp - self._seen, stamp
        if gap > self.max_gap or now - stamp > self.max_gap:
            self.late_samples += 1
            self.on_time, self.late_by = 0, max(gap, now - stamp)
        else:
            self.on_time += 1
        longest = min(self.max_gap, max(longest_dt, self.period))
        return float(np.clip(gap, SHORTEST_DT * self.period, longest)) if gap == gap else self.period

    @property
    def stalled(self) -> bool:
        return self.on_time < self.resume_samples

    def forgive(self) -> None:
        """A new arming starts on time (the stall before it was the drives', not the loop's)."""
        self.on_time = self.resume_samples


class ArmingDebounce:
    """Inputs must stay trusted for ``needed`` consecutive arm samples, each within ``max_gap`` of the one
    before (a longer gap starts the count again), before the drives arm."""

    def __init__(self, needed: int, max_gap: float) -> None:
        self.needed, self.max_gap = needed, max_gap
        self.count = 0
        self._stamp = float("-inf")

    def sample(self, stamp: float) -> bool:
        """Count ``stamp`` (once); whether the inputs are now trusted long enough."""
        if stamp != self._stamp:
            self.count = self.count + 1 if stamp - self._stamp <= self.max_gap else 1
            self._stamp = stamp
        return self.count >= self.needed

    def restart(self) -> None:
        self.count = 0
