"""Pseudo-inverse and prioritised task solutions (paper Eq. 20-26).

* ``damped_pseudo_inverse``: the right pseudo-inverse J^T (J J^T)^-1 of Eq. 20-21
  away from singularities; near them damped least squares with a damping that
  grows smoothly as the smallest singular value falls below ``threshold``
  (Maciejewski & Klein 1988), so the solution never blows up.
* ``prioritized_velocities``: the recursive task-priority solution
  q_dot_k = q_dot_{k-1} + (J_k N_{k-1})^# (x_dot_k - J_k q_dot_{k-1}),  N_k = N_{k-1} - (J_k N_{k-1})^# (J_k N_{k-1})
  (Siciliano & Slotine 1991). For two tasks it is Eq. 24/25 with the secondary
  task corrected for what the primary already does; the paper's printed form
  (I - J1^# J1) J2^# x_dot_2 keeps the primary task exact too but misses the
  secondary one even when both are feasible (docs/paper-mapping.md).
  Whenever both tasks are feasible the two orders give the same velocities
  (the minimum-norm solution of the stacked tasks); priority decides only
  when the tasks conflict, near singularities and at the edge of reach.
* ``blend``: Eq. 26 with psi = psi * I (a scalar): the task-space result is then
  the same convex blend of what each order achieves (the primary task's miss
  shrinks linearly as psi -> 1); a per-joint psi mixes joints with no
  task-space meaning.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def damped_pseudo_inverse(j: NDArray[np.float64], threshold: float = 1e-2,
                          max_damping: float = 1e-2) -> NDArray[np.float64]:
    """Right pseudo-inverse of ``j`` (m x n), damped near singularities.

    lambda^2 = max_damping^2 * (1 - (sigma_min / threshold)^2) when sigma_min < threshold, else 0.
    """
    if not np.all(np.isfinite(j)):
        raise ValueError("Jacobian contains NaN or inf")
    if j.shape[0] < j.shape[1]:
        # Wide J (the planner's tasks): J^T (J J^T + lambda^2 I)^-1 from the eigenvalues of the small J J^T.
        gram = j @ j.T
        smallest = float(np.sqrt(max(np.linalg.eigvalsh(gram)[0], 0.0)))
        damping2 = max_damping**2 * (1.0 - (smallest / threshold) ** 2) if smallest < threshold else 0.0
        if damping2 > 0 or smallest > 0:
            return j.T @ np.linalg.inv(gram + damping2 * np.eye(j.shape[0]))
    u, sigma, vt = np.linalg.svd(j, full_matrices=False)
    smallest = sigma[-1] if sigma.size else 0.0
    damping2 = max_damping**2 * (1.0 - (smallest / threshold) ** 2) if smallest < threshold else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(sigma**2 + damping2 > 1e-300, sigma / (sigma**2 + damping2), 0.0)
    return (vt.T * inv) @ u.T


def null_space_projector(j: NDArray[np.float64], j_pinv: NDArray[np.float64]) -> NDArray[np.float64]:
    """I - J^# J of Eq. 23: velocities in it do not move the task of ``j``."""
    return np.eye(j.shape[1]) - j_pinv @ j


def prioritized_solution(tasks: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
                         start: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
                         threshold: float = 1e-2, max_damping: float = 1e-2,
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(q_dot, N): velocities achieving ``tasks`` [(J_k, x_dot_k), ...] in priority order (first = highest)
    and the projector onto what they leave free; ``start`` continues the recursion from an earlier (q_dot, N)."""
    n = tasks[0][0].shape[1]
    q_dot, projector = (np.zeros(n), np.eye(n)) if start is None else start
    for j, x_dot in tasks:
        jn = j @ projector
        jn_pinv = damped_pseudo_inverse(jn, threshold, max_damping)
        q_dot = q_dot + jn_pinv @ (np.asarray(x_dot, dtype=float) - j @ q_dot)
        projector = projector - jn_pinv @ jn
    return q_dot, projector


def prioritized_velocities(tasks: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
                           threshold: float = 1e-2, max_damping: float = 1e-2) -> NDArray[np.float64]:
    """Joint velocities achieving ``tasks`` in priority order (``prioritized_solution`` without the projector)."""
    return prioritized_solution(tasks, None, threshold, max_damping)[0]


def blend(psi: float, q_dot_1: NDArray[np.float64], q_dot_2: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq. 26: psi q_dot_1 + (1 - psi) q_dot_2, psi in [0, 1]."""
    if not 0.0 <= psi <= 1.0:
        raise ValueError(f"psi must lie in [0, 1], got {psi}")
    return psi * q_dot_1 + (1.0 - psi) * q_dot_2
