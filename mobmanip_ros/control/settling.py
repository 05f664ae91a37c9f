"""Start-up without sag: after a fresh arming the law's integral is empty, so under a payload the model does not
know the arm sags until the integral takes it up; a planner that starts from the measured pose would start
from the sag and keep it, and the hold (a PD plus the integral's frozen torque) would let it sag meanwhile. So
after a fresh arming the law holds the armed pose at rest, and tracking starts only once the arm is back
within ``tolerance`` of it for SETTLED_SAMPLES samples running and a fresh reference has come (the settling
gives up after ``timeout`` if the arm does not come back; docs/safety.md)."""
from __future__ import annotations

import numpy as np

SETTLED_SAMPLES = 10
"""Consecutive samples within the tolerance that settle the arm."""


class StartupSettle:
    """The pose to hold after a fresh arming, until it is held and the planner is heard (``target`` is None when
    not settling)."""

    def __init__(self, tolerance: float, timeout: float) -> None:
        self.tolerance, self.timeout = tolerance, timeout
        self.target: np.ndarray | None = None
        self.error = 0.0                  # rad: the arm's largest error at the latest sample
        self.held = False                 # the arm has been within the tolerance for SETTLED_SAMPLES
        self._started, self._within = 0.0, 0

    def begin(self, position: np.ndarray, now: float) -> None:
        """Hold ``position`` (10 actuators) from ``now``; a zero timeout turns settling off."""
        self.target = np.array(position, dtype=float) if self.timeout > 0 else None
        self._started, self._within, self.error, self.held = now, 0, 0.0, False

    def end(self) -> None:
        self.target = None

    def update(self, position: np.ndarray, now: float, reference_fresh: bool) -> str:
        """After a new sample: '' while settling (or not settling), 'settled' or 'timed out' when it ends now."""
        if self.target is None:
            return ""
        self.error = float(np.abs(position[4:] - self.target[4:]).max())
        self._within = self._within + 1 if self.error <= self.tolerance else 0
        self.held = self.held or self._within >= SETTLED_SAMPLES
        if self.held and reference_fresh:
            self.target = None
            return "settled"
        if not self.held and now - self._started > self.timeout:
            self.target = None
            return "timed out"
        return ""

    def reason(self) -> str:
        waiting = ("the arm is settled; tracking starts with the first fresh reference" if self.held else
                   f"tracking starts within {self.tolerance * 1e3:g} mrad for {SETTLED_SAMPLES} samples and a "
                   f"fresh reference, or after {self.timeout:g} s")
        return (f"settling: the law holds the armed pose (largest arm error {self.error * 1e3:.2f} mrad; "
                f"{waiting})")
