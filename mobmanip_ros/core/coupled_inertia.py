"""The whole body's inertia in actuator space, with the arm's reaction on the platform kept.

Eq. 11 is block-diagonal: the wheels' J of Eq. 10 (the arm a point mass at its mount) and the arm's H(q), as
if each moved alone. The robot's true actuator-space inertia couples them (the F_rd of Eq. 9): with the
whole-body mass matrix M(q) of the planar base and the arm, and T the map of Eq. 16 from actuator rates u
(wheels A-D, arm joints) to the base twist and joint rates (no slip),

    M_u(q) = T^T M(q) T + J_w diag(1, 1, 1, 1, 0, ..., 0).

A law that scales its commanded acceleration by the block-diagonal inertia applies, in the coupled modes
(the arm swinging against the platform), up to 2.5 times the gain it was designed for (the largest
eigenvalue of M_u^-1 M_Eq.11 over the arm's workspace, on the fake's robot), which at 250 Hz with a few
ms of latency is past the sampled loop's stability. Scaling it by M_u keeps the designed gain in every
mode. An extension beyond the paper; the feed-forward stays Eq. 11's.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.robot_model import build_whole_body_model

N_WHEELS, N_BASE = 4, 3


class CoupledInertia:
    """M_u(q) of the nominal robot (no payload), at heading 0 (M_u does not depend on it)."""

    def __init__(self, cfg: RobotConfig) -> None:
        p = cfg.platform
        self._model = build_whole_body_model(cfg)
        self._data = self._model.createData()
        n_arm = self._model.nv - N_BASE
        self._t = np.zeros((N_BASE + n_arm, N_WHEELS + n_arm))
        self._t[:N_BASE, :N_WHEELS] = MecanumKinematics(p.wheel_radius, p.half_wheelbase, p.half_track).forward_matrix
        self._t[N_BASE:, N_WHEELS:] = np.eye(n_arm)
        self._t_transposed = np.ascontiguousarray(self._t.T)
        self._q = np.zeros(self._model.nq)
        nv = self._model.nv
        lower = np.tril_indices(nv, -1)       # flat indices: a tenth of the cost of the pair-of-arrays form
        self._lower, self._upper = np.ravel_multi_index(lower, (nv, nv)), np.ravel_multi_index(lower[::-1], (nv, nv))
        self._wheel_diagonal = slice(0, (N_WHEELS - 1) * (N_WHEELS + n_arm + 1) + 1, N_WHEELS + n_arm + 1)
        self._wheel_inertia = p.wheel_inertia

    def matrix_unchecked(self, q_arm: NDArray[np.float64]) -> NDArray[np.float64]:
        """M_u at the arm posture ``q_arm`` (the caller's finite float vector: the law's hot path)."""
        self._q[N_BASE:] = q_arm
        m = pin.crba(self._model, self._data, self._q)       # upper triangle, C-ordered
        flat = m.reshape(-1)
        flat[self._lower] = flat[self._upper]
        out = self._t_transposed @ m @ self._t
        out.flat[self._wheel_diagonal] += self._wheel_inertia
        return out
