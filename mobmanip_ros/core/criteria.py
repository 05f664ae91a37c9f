"""Switching criteria that set psi of Eq. 26 (paper §3.3, Eq. 27-28), smoothed and with hysteresis.

psi = 1 gives the TCP task priority (Eq. 24), psi = 0 the platform task (Eq. 25).
The target of psi is 0 when any criterion says the arm cannot do the job from
where the platform is: the target is out of the arm's reach of the platform
(Eq. 27), the arm is near a singularity (its manipulability ratio mu of Eq. 28
is large), or the TCP task has run longer than ``max_tcp_time`` without
converging (the motion-time criterion: the time counts while the TCP leads and D_TCP-M of Eq. 27, the TCP task's
error, exceeds the goal's tolerance, and restarts with every goal and whenever that error is met, so a
trajectory the TCP follows is never handed over for its length). Each criterion switches with
hysteresis; psi then moves towards its target at ``psi_rate`` per second, so
the blended reference never jumps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def target_distance(point: ArrayLike, target: ArrayLike) -> float:
    """Eq. 27: D = ||P_i - P_M||."""
    return float(np.linalg.norm(np.asarray(point, dtype=float) - np.asarray(target, dtype=float)))


def manipulability_ratio(j: NDArray[np.float64]) -> float:
    """Eq. 28: mu = lambda_max / lambda_min of J J^T (>= 1; infinite at a singularity)."""
    gram = j @ j.T
    extremes = _extreme_eigenvalues_3x3(gram) if gram.shape == (3, 3) else None
    if extremes is None:
        eigenvalues = np.linalg.eigvalsh(gram)
        extremes = eigenvalues[0], eigenvalues[-1]
    smallest, largest = extremes
    return float(largest / smallest) if smallest > 1e-12 * max(largest, 1e-300) else float("inf")


def _extreme_eigenvalues_3x3(gram: NDArray[np.float64]) -> tuple[float, float] | None:
    """(lambda_min, lambda_max) of a symmetric 3x3 in closed form (Smith 1961: the eigenvalues are
    q + 2 p cos(phi + 2 pi k / 3) with phi = acos(det((A - q I) / p) / 2) / 3), to about 10 eps |A| like
    LAPACK's. None where that does not hold: not finite, or two eigenvalues so close that acos, near +-1,
    loses half the digits."""
    (a, b, c), (_, d, e), (_, _, f) = gram.tolist()
    off = b * b + c * c + e * e
    if not math.isfinite(off + a + d + f):
        return None
    if off == 0.0:
        return min(a, d, f), max(a, d, f)
    q = (a + d + f) / 3.0
    a, d, f = a - q, d - q, f - q
    p = math.sqrt((a * a + d * d + f * f + 2.0 * off) / 6.0)
    r = (a * (d * f - e * e) - b * (b * f - e * c) + c * (b * e - d * c)) / (2.0 * p * p * p)
    if abs(r) > 1.0 - 1e-4:
        return None
    phi = math.acos(r) / 3.0
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0), q + 2.0 * p * math.cos(phi)


@dataclass(frozen=True)
class SwitchingParameters:
    # m, TCP task first when the target is this close to the arm's shoulder. With the hysteresis the band is
    # [0.6, 0.8] m: TCP first within 71 % of the UR5e's rated 0.85 m reach, platform first beyond 94 % of it.
    reach: float = 0.7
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
    tcp_time: float           # s the TCP task has had priority since this goal began or it last converged


class PrioritySwitch:
    """Holds psi and the hysteresis state of the three criteria."""

    def __init__(self, params: SwitchingParameters, psi: float = 0.0) -> None:
        self.params = params
        self.psi = psi
        self._out_of_reach: bool | None = None      # None: decided by the next reading
        self._singular: bool | None = None
        self.reason = "start"

    def reset(self) -> None:
        """A new goal: criteria re-evaluated from scratch, psi kept (continuity)."""
        self._out_of_reach = None
        self._singular = None

    def update(self, reading: CriteriaReading, dt: float) -> float:
        """psi after ``dt`` with this reading. After a reset each criterion starts from the side of its
        threshold the reading is on, and only then switches with hysteresis: started on one side, a reading
        inside the band (the home posture's target is 0.605 m from the shoulder, inside [0.6, 0.8]) would
        otherwise keep whichever side the start assumed."""
        p = self.params
        if self._out_of_reach is None:
            self._out_of_reach = reading.platform_distance > p.reach
        elif self._out_of_reach and reading.platform_distance < p.reach - p.reach_hysteresis:
            self._out_of_reach = False
        elif not self._out_of_reach and reading.platform_distance > p.reach + p.reach_hysteresis:
            self._out_of_reach = True
        if self._singular is None:
            self._singular = reading.mu > p.mu_max
        elif self._singular and reading.mu < p.mu_max - p.mu_hysteresis:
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
        self.psi = float(min(max(target, self.psi - step), self.psi + step))
        return self.psi
