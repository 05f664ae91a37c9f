"""Identification model, base parameters and least squares (paper Eq. 31-32, 35-40).

The full parameter vector is the 66 inertial parameters of ``ArmDynamics`` (10 per link plus the
rotor inertias) followed by viscous and Coulomb friction per joint: tau = Y(q, q_dot, q_dd) P.
Base parameters (Eq. 32) come from a QR decomposition with column pivoting of Y stacked over random
states: the first r pivots are independent columns, the rest are combinations of them,
Y_dep = Y_ind beta, so P_base = P_ind + beta P_dep = K P with K = [I beta] (in pivot order).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import qr
from scipy.signal import savgol_filter

from mobmanip_ros.core.dynamics import ArmDynamics


def identification_regressor(arm: ArmDynamics, q: NDArray, v: NDArray, a: NDArray,
                             sign_velocity: float = 0.02) -> NDArray[np.float64]:
    """Y (n x (11n + 2n)): Eq. 31's regressor with friction columns F_v q_dot and F_c sign(q_dot)."""
    return np.hstack([arm.regressor(q, v, a), np.diag(v), np.diag(np.tanh(np.asarray(v) / sign_velocity))])


def full_parameters(arm: ArmDynamics) -> NDArray[np.float64]:
    """P of ``identification_regressor`` for ``arm`` (its inertial parameters, then its friction)."""
    return np.concatenate([arm.inertial_parameters(), arm.viscous_friction, arm.coulomb_friction])


def stacked_regressor(arm: ArmDynamics, q: NDArray, v: NDArray, a: NDArray) -> NDArray[np.float64]:
    """Y of every sample stacked (samples * n rows)."""
    return np.vstack([identification_regressor(arm, *x) for x in zip(q, v, a, strict=True)])


@dataclass(frozen=True)
class BaseParameters:
    """The base-parameter map of Eq. 32."""

    independent: NDArray[np.int64]     # columns of the full regressor kept
    dependent: NDArray[np.int64]
    beta: NDArray[np.float64]          # Y_dep = Y_ind beta
    n_full: int

    @property
    def rank(self) -> int:
        return self.independent.size

    def matrix(self) -> NDArray[np.float64]:
        """K (r x n_full): P_base = K P."""
        k = np.zeros((self.rank, self.n_full))
        k[:, self.independent] = np.eye(self.rank)
        k[:, self.dependent] = self.beta
        return k

    def reduce(self, y: NDArray) -> NDArray[np.float64]:
        """The base regressor W_min: the independent columns of Y."""
        return y[:, self.independent]

    def names(self, joint_names: tuple[str, ...]) -> list[str]:
        return [full_parameter_name(i, joint_names) for i in self.independent]


PER_LINK = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")


def full_parameter_name(i: int, joint_names: tuple[str, ...]) -> str:
    n = len(joint_names)
    if i < 10 * n:
        return f"{PER_LINK[i % 10]}_{i // 10 + 1}"
    kind = ("Ia", "Fv", "Fc")[(i - 10 * n) // n]
    return f"{kind}_{(i - 10 * n) % n + 1}"


def base_parameters(arm: ArmDynamics, samples: int = 200, seed: int = 0, tolerance: float = 1e-8) -> BaseParameters:
    """Eq. 32 by numerical QR on random states (the structure does not depend on the values)."""
    rng = np.random.default_rng(seed)
    n = arm.n
    q = rng.uniform(-np.pi, np.pi, (samples, n))
    v, a = rng.normal(0, 2, (samples, n)), rng.normal(0, 5, (samples, n))
    y = stacked_regressor(arm, q, v, a)
    _, r, pivots = qr(y, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > tolerance * diag[0]))
    independent, dependent = np.sort(pivots[:rank]), np.sort(pivots[rank:])
    beta, *_ = np.linalg.lstsq(y[:, independent], y[:, dependent], rcond=None)
    beta[np.abs(beta) < 1e-10] = 0.0
    return BaseParameters(independent, dependent, beta, y.shape[1])


def differentiate(position: NDArray, dt: float, window: float = 0.25, order: int = 4
                  ) -> tuple[NDArray, NDArray, NDArray]:
    """Smoothed position, velocity and acceleration by a Savitzky-Golay filter (zero phase) over ``window`` s."""
    length = max(order + 3, int(round(window / dt)) | 1)
    return tuple(savgol_filter(position, length, order, deriv=k, delta=dt, axis=0) for k in (0, 1, 2))


def smooth(signal: NDArray, dt: float, window: float = 0.25, order: int = 4) -> NDArray:
    """The same zero-phase smoothing applied to torques, so they match the differentiated motion."""
    return differentiate(signal, dt, window, order)[0]


@dataclass(frozen=True)
class Estimate:
    parameters: NDArray[np.float64]    # base parameters
    condition_number: float            # cond(W) of Eq. 37
    residual_std: NDArray[np.float64]  # per joint, N m
    weighted: bool


def least_squares(w: NDArray, tau: NDArray, n: int, weighted: bool = True) -> Estimate:
    """Ordinary, then (optionally) weighted least squares with weights 1/sigma_j^2 per joint."""
    stacked = tau.reshape(-1)
    p, *_ = np.linalg.lstsq(w, stacked, rcond=None)
    sigma = np.sqrt(np.mean((w @ p - stacked).reshape(-1, n) ** 2, axis=0)) + 1e-9
    if weighted:
        weights = np.tile(1.0 / sigma, stacked.size // n)
        p, *_ = np.linalg.lstsq(w * weights[:, None], stacked * weights, rcond=None)
        sigma = np.sqrt(np.mean((w @ p - stacked).reshape(-1, n) ** 2, axis=0))
    return Estimate(p, float(np.linalg.cond(w)), sigma, weighted)


def nmse(measured: NDArray, predicted: NDArray) -> NDArray[np.float64]:
    """Eq. 39 per joint, normalised so that 1 means "no better than predicting zero": sum (tau - tau_hat)^2 / sum tau^2.

    (The paper divides each squared error by |tau|, which is undefined where the torque crosses zero.)
    """
    return np.sum((measured - predicted) ** 2, axis=0) / np.maximum(np.sum(measured**2, axis=0), 1e-12)


def consistent_full_parameters(base: BaseParameters, base_values: NDArray, prior: NDArray) -> NDArray[np.float64]:
    """A full parameter vector with exactly these base values, as close to ``prior`` (the nominal model) as possible."""
    k = base.matrix()
    return prior + np.linalg.pinv(k) @ (base_values - k @ prior)
