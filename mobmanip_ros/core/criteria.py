"""Switching criteria that set psi of Eq. 26 (paper §3.3, Eq. 27-28), smoothed and with hysteresis.

psi = 1 gives the TCP task priority (Eq. 24), psi = 0 the platform task (Eq. 25).
The target of psi is 0 when any criterion says the arm cannot do the job from
where the platform is: the target is out of the arm's reach of the platform
(Eq. 27), the arm is near a singularity (its manipulability ratio mu of Eq. 28
is large), or the TCP task has run longer than ``max_tcp_time`` without
converging (the motion-time criterion). Each criterion switches with
hysteresis; psi then moves towards its target at ``psi_rate`` per second, so
the blended reference never jumps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def target_distance(point: ArrayLike, target: ArrayLike) -> float:
    """Eq. 27: D = ||P_i - P_M||."""
    return float(np.linalg.norm(np.asarray(point, dtype=float) - np.asarray(target, dtype=float)))


def manipulability_ratio(j: NDArray[np.float64]) -> float:
    """Eq. 28: mu = lambda_max / lambda_min of J J^T (>= 1; infinite at a singularity)."""
    eigenvalues = np.linalg.eigvalsh(j @ j.T)
    smallest = eigenvalues[0]
    return float(eigenvalues[-1] / smallest) if smallest > 1e-12 * max(eigenvalues[-1], 1e-300) else float("inf")


@dataclass(frozen=True)
class SwitchingParameters:
    reach: float = 0.7               # m, TCP task first when the target is this close to the arm's shoulder
    reach_hysteresis: float = 0.1    # m
    mu_max: float = 400.0            # manipulability ratio above which the arm counts as near-singular
    mu_hysteresis: float = 100.0
    max_tcp_time: float = 20.0       # s, TCP-first motion longer than this hands priority to the platform
    psi_rate: float = 1.0            # 1/s, largest change of psi per second


@dataclass(frozen=True)
class CriteriaReading:
    tcp_distance: float       # D_TCP-M (Eq. 27)
    platform_distance: float  # D_C-M (Eq. 27), from the arm's shoulder
    mu: float                 # Eq. 28
    tcp_time: float           # s the TCP task has had priority for this goal


class PrioritySwitch:
    """Holds psi and the hysteresis state of the three criteria."""

    def __init__(self, params: SwitchingParameters, psi: float = 0.0) -> None:
        self.params = params
        self.psi = psi
        self._out_of_reach = True
        self._singular = False
        self.reason = "start"

    def reset(self) -> None:
        """A new goal: criteria re-evaluated from scratch, psi kept (continuity)."""
        self._out_of_reach = True
        self._singular = False

    def update(self, reading: CriteriaReading, dt: float) -> float:
        p = self.params
        if self._out_of_reach and reading.platform_distance < p.reach - p.reach_hysteresis:
            self._out_of_reach = False
        elif not self._out_of_reach and reading.platform_distance > p.reach + p.reach_hysteresis:
            self._out_of_reach = True
        if self._singular and reading.mu < p.mu_max - p.mu_hysteresis:
            self._singular = False
        elif not self._singular and reading.mu > p.mu_max + p.mu_hysteresis:
            self._singular = True
        overtime = reading.tcp_time > p.max_tcp_time
        if self._out_of_reach:
            target, self.reason = 0.0, "target out of the arm's reach: platform first"
        elif self._singular:
            target, self.reason = 0.0, "arm near a singularity: platform first"
        elif overtime:
            target, self.reason = 0.0, "TCP-first motion took too long: platform first"
        else:
            target, self.reason = 1.0, "target within reach: TCP first"
        step = p.psi_rate * dt
        self.psi = float(np.clip(target, self.psi - step, self.psi + step))
        return self.psi
