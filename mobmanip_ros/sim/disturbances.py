"""Disturbances of the simulated platform: the paper's slip windows and random slip noise (§5)."""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class SlipSchedule:
    """Slip ratio per wheel (Eq. 14) as a function of sim time.

    Inside any [start, end) window the wheels slip by ``ratio``; outside, not.
    ``noise_std`` adds |N(0, std)| per wheel and query (slip only ever reduces
    traction), clipped so the ratio stays in [0, 1].
    """

    def __init__(self, ratio: np.ndarray, windows: Sequence[float], noise_std: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:
        if len(windows) % 2:
            raise ValueError(f"slip_windows needs start/end pairs, got {len(windows)} values")
        pairs = np.asarray(windows, dtype=float).reshape(-1, 2)
        if np.any(pairs[:, 1] <= pairs[:, 0]):
            raise ValueError(f"every slip window must end after it starts, got {pairs.tolist()}")
        self.ratio = np.asarray(ratio, dtype=float)
        self.windows = [(float(a), float(b)) for a, b in pairs]
        self.noise_std = noise_std
        self._rng = rng or np.random.default_rng()

    def active(self, t: float) -> bool:
        return any(start <= t < end for start, end in self.windows)

    def at(self, t: float) -> np.ndarray:
        slip = self.ratio.copy() if self.active(t) else np.zeros_like(self.ratio)
        if self.noise_std > 0:
            slip = slip + np.abs(self._rng.normal(0.0, self.noise_std, slip.size))
        return np.minimum(np.maximum(slip, 0.0), 1.0)      # np.clip's value, without its wrapper's cost
