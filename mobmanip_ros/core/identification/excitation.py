"""Fourier excitation trajectory (Eq. 33-34), optimised for the condition number of the regressor (Eq. 37).

q_i(t) = sum_l [a_il/(w l) sin(w l t) - b_il/(w l) cos(w l t)] + q_i0, with period T = 2 pi / w.
Eq. 33's boundary conditions are built in rather than constrained: sum_l a_il = 0 gives q_dot(0) = 0,
sum_l l b_il = 0 gives q_dd(0) = 0 (a_i1 and b_i1 are solved from the others), and
q_i0 = q_init,i + sum_l b_il/(w l) gives q(0) = q_init; periodicity repeats all three at t = T.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.optimize import minimize


@dataclass(frozen=True)
class FourierExcitation:
    """Coefficients a, b (n x N), fundamental w (rad/s) and the start/end posture."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    omega: float
    q_init: NDArray[np.float64]

    @classmethod
    def from_free(cls, free: NDArray, n: int, harmonics: int, omega: float, q_init: NDArray) -> FourierExcitation:
        """Build from the free coefficients (a_il, b_il for l >= 2), satisfying Eq. 33 exactly."""
        free = np.asarray(free, float).reshape(2, n, harmonics - 1)
        a = np.zeros((n, harmonics))
        b = np.zeros((n, harmonics))
        a[:, 1:], b[:, 1:] = free
        a[:, 0] = -a[:, 1:].sum(axis=1)
        b[:, 0] = -(np.arange(2, harmonics + 1) * b[:, 1:]).sum(axis=1)
        return cls(a, b, omega, np.asarray(q_init, float))

    @property
    def period(self) -> float:
        return 2 * np.pi / self.omega

    def sample(self, t: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """(q, q_dot, q_dd) at times ``t`` (s), each len(t) x n."""
        t = np.atleast_1d(np.asarray(t, float))
        harm = np.arange(1, self.a.shape[1] + 1)
        wl = self.omega * harm
        s, c = np.sin(np.outer(t, wl)), np.cos(np.outer(t, wl))
        q0 = self.q_init + (self.b / wl).sum(axis=1)
        q = s @ (self.a / wl).T - c @ (self.b / wl).T + q0
        qd = c @ self.a.T + s @ self.b.T
        qdd = -s @ (self.a * wl).T + c @ (self.b * wl).T
        return q, qd, qdd

    def limit_violation(self, position: NDArray, velocity: NDArray, acceleration: NDArray,
                        samples: int = 400) -> float:
        """Largest excess over the limits, as a fraction of the limit (0 when all are met)."""
        q, qd, qdd = self.sample(np.linspace(0, self.period, samples))
        excess = [np.max(np.abs(x) / lim) - 1.0 for x, lim in ((q, position), (qd, velocity), (qdd, acceleration))]
        return max(0.0, *excess)


def scaled_to_limits(traj: FourierExcitation, position: NDArray, velocity: NDArray, acceleration: NDArray,
                     margin: float = 0.95, samples: int = 400) -> FourierExcitation:
    """The trajectory with each joint scaled to touch its own tightest limit (times ``margin``).

    Joint i's q_i - q_init,i, q_dot_i and q_dd_i are linear in its coefficients a_i, b_i alone, so one factor
    per joint scales all three and keeps Eq. 33. A common factor would leave every joint but one short of its
    limits: the weakly loaded joints (the pan, the wrists) would then be excited least, and their columns of W
    drown in the torque noise. ``position`` bounds |q - q_init| per joint.
    """
    q, qd, qdd = traj.sample(np.linspace(0, traj.period, samples))
    peaks = np.max([np.max(np.abs(q - traj.q_init), axis=0) / position, np.max(np.abs(qd), axis=0) / velocity,
                    np.max(np.abs(qdd), axis=0) / acceleration], axis=0)
    factor = (margin / np.maximum(peaks, 1e-12))[:, None]
    return FourierExcitation(traj.a * factor, traj.b * factor, traj.omega, traj.q_init)


def optimise_excitation(condition_number: Callable[[FourierExcitation], float], n: int, q_init: NDArray,
                        position_range: NDArray, velocity_limit: NDArray, acceleration_limit: NDArray,
                        harmonics: int = 5, omega: float = 0.2 * np.pi, seed: int = 0, candidates: int = 60,
                        iterations: int = 400, progress: Callable[[str], None] | None = None,
                        ) -> tuple[FourierExcitation, float]:
    """Minimise cond(W) (Eq. 37) over trajectories that meet the limits.

    Every candidate's joints are scaled onto their limits (``scaled_to_limits``), so the search is over shapes
    only: a random search over ``candidates`` shapes, then Nelder-Mead from the best.
    """
    rng = np.random.default_rng(seed)
    size = 2 * n * (harmonics - 1)

    def shaped(x: NDArray) -> FourierExcitation:
        return scaled_to_limits(FourierExcitation.from_free(x, n, harmonics, omega, q_init), position_range,
                                velocity_limit, acceleration_limit)

    def cost(x: NDArray) -> float:
        return float(np.log10(condition_number(shaped(x))))

    scored = []
    for k in range(candidates):
        x = rng.normal(0.0, 1.0, size)
        scored.append((cost(x), x))
        if progress and (k + 1) % 20 == 0:
            progress(f"excitation: {k + 1}/{candidates} random shapes, best cond(W) {10 ** min(scored)[0]:.1f}")
    start = min(scored, key=lambda item: item[0])[1]
    result = minimize(cost, start, method="Nelder-Mead", options={"maxiter": iterations, "xatol": 1e-3,
                                                                  "fatol": 1e-4})
    if progress:
        progress(f"excitation: refined to cond(W) {10 ** result.fun:.1f}")
    best = shaped(result.x)
    return best, float(condition_number(best))


def save_excitation(path: str, traj: FourierExcitation, condition: float, **extra: object) -> None:
    """The excitation file; ``extra`` keys (e.g. what the run was played on) are kept beside it."""
    Path(path).write_text(yaml.safe_dump({"a": traj.a.tolist(), "b": traj.b.tolist(), "omega": float(traj.omega),
                                          "q_init": traj.q_init.tolist(), "condition_number": float(condition),
                                          **extra}))


def load_excitation(path: str) -> FourierExcitation:
    data = yaml.safe_load(Path(path).read_text())
    return FourierExcitation(np.array(data["a"]), np.array(data["b"]), float(data["omega"]),
                             np.array(data["q_init"]))
