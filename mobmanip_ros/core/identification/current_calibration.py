"""Eq. 38 from data: each joint's torque sensitivity K_id and offset B_id, identified with a known payload.

From currents alone the dynamics are known only up to one scale: W P_base = K I + B holds as well for
(s P_base, s K, s B). A second run with a payload of known mass and centre of mass fixes the scale, since
the payload's torque Y_payload(q, q_dot, q_dd) p_payload is known in newtons. Stacking both runs,

    [ W_a  -diag(I_a)  -1 ] [P_base]   [      0       ]
    [ W_b  -diag(I_b)  -1 ] [  K   ] = [ -Y_b p_payload]
                            [  B   ]

is linear in all unknowns and is solved by least squares, weighted per joint by its residual. This is
the known-payload method of Gautier and Briot ("Global identification of joint drive gains and dynamic
parameters of robots", ASME J. Dyn. Sys. Meas. Control 136, 2014).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.robot_model import FLANGE_FRAME


def payload_parameter_change(arm: ArmDynamics, mass: float, com: ArrayLike) -> NDArray[np.float64]:
    """The change of the full parameter vector (``estimation.full_parameters``) that a point mass ``mass`` (kg)
    at ``com`` (m, flange frame) makes: it adds to the inertial parameters of the flange's link."""
    model = arm.model
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    link = flange.parentJoint - 1
    delta = np.zeros(13 * arm.n)
    payload = pin.Inertia(float(mass), flange.placement.act(np.asarray(com, float)), np.zeros((3, 3)))
    delta[10 * link:10 * link + 10] = payload.toDynamicParameters()
    return delta


@dataclass(frozen=True)
class DriveCalibration:
    """Eq. 38 per joint, tau = K_id I + B_id, and the fit it came from."""

    torque_constant: NDArray[np.float64]   # K_id, N m / A
    torque_offset: NDArray[np.float64]     # B_id, N m
    torque_constant_std: NDArray[np.float64]   # standard deviations from the fit's covariance
    torque_offset_std: NDArray[np.float64]
    base_parameters: NDArray[np.float64]   # P_base of the joint fit (both runs)
    residual_std: NDArray[np.float64]      # per joint, N m
    condition_number: float                # of the stacked, column-scaled system

    def reliable(self, relative_std: float) -> NDArray[np.bool_]:
        """Joints whose K_id is known to within ``relative_std`` (one standard deviation)."""
        return self.torque_constant_std < relative_std * np.abs(self.torque_constant)

    def torque(self, current: NDArray) -> NDArray[np.float64]:
        return np.asarray(current) * self.torque_constant + self.torque_offset


def _current_block(current: NDArray) -> NDArray[np.float64]:
    """Rows (samples * n) x columns (K_1..K_n, B_1..B_n): -diag(I_k) and -1 per sample."""
    samples, n = current.shape
    k = np.zeros((samples, n, n))
    k[:, np.arange(n), np.arange(n)] = -current
    b = np.broadcast_to(-np.eye(n), (samples, n, n))
    return np.concatenate([k, b], axis=2).reshape(samples * n, 2 * n)


def calibrate_drives(w_without: NDArray, current_without: NDArray, w_with: NDArray, current_with: NDArray,
                     payload_torque: NDArray, correlated_samples: int = 1) -> DriveCalibration:
    """Solve the stacked system above; ``w_*`` are base regressors (samples * n rows), currents (samples, n),
    ``payload_torque`` (samples, n) the known payload's torque along the second run. The covariance is
    inflated by ``correlated_samples``, the number of neighbouring samples the smoothing makes dependent."""
    n = current_without.shape[1]
    a = np.vstack([np.hstack([w_without, _current_block(current_without)]),
                   np.hstack([w_with, _current_block(current_with)])])
    rhs = np.concatenate([np.zeros(current_without.size), -np.asarray(payload_torque).reshape(-1)])
    scale = 1.0 / np.maximum(np.linalg.norm(a, axis=0), 1e-12)       # column scaling: parameters of mixed units
    weights = np.ones(rhs.size)
    for _ in range(2):                                                 # OLS, then weighted by the joint residuals
        x, *_ = np.linalg.lstsq(a * scale * weights[:, None], rhs * weights, rcond=None)
        x = x * scale
        sigma = np.sqrt(np.mean((a @ x - rhs).reshape(-1, n) ** 2, axis=0)) + 1e-12
        weights = np.tile(1.0 / sigma, rhs.size // n)
    weighted = a * scale * weights[:, None]
    covariance = correlated_samples * np.outer(scale, scale) * np.linalg.pinv(weighted.T @ weighted)
    std = np.sqrt(np.diag(covariance))
    r = w_without.shape[1]
    return DriveCalibration(x[r:r + n], x[r + n:], std[r:r + n], std[r + n:], x[:r], sigma,
                            float(np.linalg.cond(a * scale)))
