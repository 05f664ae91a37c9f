"""Identification model, base parameters and least squares (paper Eq. 31-32, 35-40).

The full parameter vector is the 66 inertial parameters of ``ArmDynamics`` (10 per link plus the
rotor inertias) followed by viscous and Coulomb friction per joint: tau = Y(q, q_dot, q_dd) P.
Base parameters (Eq. 32) come from Y stacked over random states: columns are kept in a fixed order
(``base_parameters``) while they add to the span of those kept, the rest are combinations of them,
Y_dep = Y_ind beta, so P_base = P_ind + beta P_dep = K P.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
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
TABLE_1 = ("I_xx", "I_xy", "I_xz", "I_yz", "I_zz", "mc_x", "mc_y")
"""The paper's Table 1 columns (Eq. 30's set): tried first in each link, so the base set keeps them where it can."""


def full_parameter_name(i: int, joint_names: tuple[str, ...]) -> str:
    n = len(joint_names)
    if i < 10 * n:
        return f"{PER_LINK[i % 10]}_{i // 10 + 1}"
    kind = ("Ia", "Fv", "Fc")[(i - 10 * n) // n]
    return f"{kind}_{(i - 10 * n) % n + 1}"


def _independent_in_order(y: NDArray, order: list[int], tolerance: float) -> list[int]:
    """The columns of ``y``, tried in ``order``, that are not combinations of those kept before them."""
    norms = np.linalg.norm(y, axis=0)
    basis = np.zeros((y.shape[0], 0))
    kept = []
    for i in order:
        if norms[i] <= tolerance * norms.max():
            continue
        c = y[:, i] / norms[i]
        for _ in range(2):                          # Gram-Schmidt, re-orthogonalised
            c = c - basis @ (basis.T @ c)
        if np.linalg.norm(c) > tolerance ** 0.5:
            basis = np.column_stack([basis, c / np.linalg.norm(c)])
            kept.append(i)
    return kept


def base_parameters(arm: ArmDynamics, samples: int = 200, seed: int = 0, tolerance: float = 1e-12) -> BaseParameters:
    """Eq. 32 on random states (the structure does not depend on the values), in two steps.

    The rigid-body base set comes from the link columns alone, each link's tried in Table 1's order, so it is
    Table 1's XX, XY, XZ, YZ, ZZ, MX, MY wherever the kinematics allow (36 for this arm: ZZ alone for link 1).
    Then each rotor inertia and friction column is kept if the links do not already span it (Ia_1 does
    not add to ZZ_1's column, so it is lumped into it). The dependent columns are regressed on the kept ones.
    """
    rng = np.random.default_rng(seed)
    n = arm.n
    q = rng.uniform(-np.pi, np.pi, (samples, n))
    v, a = rng.normal(0, 2, (samples, n)), rng.normal(0, 5, (samples, n))
    y = stacked_regressor(arm, q, v, a)
    rank = {name: k for k, name in enumerate(TABLE_1 + tuple(x for x in PER_LINK if x not in TABLE_1))}
    links = sorted(range(10 * n), key=lambda i: (i // 10, rank[PER_LINK[i % 10]]))
    independent = np.sort(_independent_in_order(y, links + list(range(10 * n, y.shape[1])), tolerance))
    dependent = np.setdiff1d(np.arange(y.shape[1]), independent)
    beta, *_ = np.linalg.lstsq(y[:, independent], y[:, dependent], rcond=None)
    beta[np.abs(beta) < 1e-10] = 0.0
    return BaseParameters(independent, dependent, beta, y.shape[1])


def differentiate(position: NDArray, dt: float, window: float = 0.25, order: int = 4, periodic: bool = False
                  ) -> tuple[NDArray, NDArray, NDArray]:
    """Smoothed position, velocity and acceleration by a Savitzky-Golay filter (zero phase) over ``window`` s;
    ``periodic``: the rows are one period of a periodic signal, filtered across its wrap-around."""
    length = max(order + 3, int(round(window / dt)) | 1)
    mode = "wrap" if periodic else "interp"
    return tuple(savgol_filter(position, length, order, deriv=k, delta=dt, axis=0, mode=mode) for k in (0, 1, 2))


def smooth(signal: NDArray, dt: float, window: float = 0.25, order: int = 4, periodic: bool = False) -> NDArray:
    """The same zero-phase smoothing applied to torques, so they match the differentiated motion."""
    return differentiate(signal, dt, window, order, periodic)[0]


@dataclass(frozen=True)
class Estimate:
    parameters: NDArray[np.float64]    # base parameters
    condition_number: float            # cond(W) of Eq. 37
    residual_std: NDArray[np.float64]  # per joint, N m
    weighted: bool
    std: NDArray[np.float64]           # standard deviation of each parameter


def least_squares(w: NDArray, tau: NDArray, n: int, weighted: bool = True, correlated_samples: int = 1,
                  keep: NDArray | None = None) -> Estimate:
    """Ordinary, then (optionally) weighted least squares with weights 1/sigma_j^2 per joint, on the rows of
    ``tau`` (samples x n) that ``keep`` (the same shape, default all) marks.

    The parameters' covariance is sigma^2 (W^T W)^-1 with the weights, inflated by ``correlated_samples``, the
    number of neighbouring samples the smoothing makes dependent."""
    stacked = tau.reshape(-1)
    rows = np.ones(stacked.size, bool) if keep is None else np.asarray(keep, bool).reshape(-1)
    a, b = w[rows], stacked[rows]
    joint = np.tile(np.arange(n), stacked.size // n)[rows]
    counts = np.maximum(np.bincount(joint, minlength=n), 1)

    def spread(p: NDArray) -> NDArray:
        return np.sqrt(np.bincount(joint, (a @ p - b) ** 2, minlength=n) / counts)

    p, *_ = np.linalg.lstsq(a, b, rcond=None)
    sigma = spread(p) + 1e-9
    weights = 1.0 / sigma[joint] if weighted else np.full(b.size, 1.0 / np.sqrt(np.mean(sigma ** 2)))
    if weighted:
        p, *_ = np.linalg.lstsq(a * weights[:, None], b * weights, rcond=None)
        sigma = spread(p)
    weighted_a = a * weights[:, None]
    std = np.sqrt(correlated_samples * np.diag(np.linalg.pinv(weighted_a.T @ weighted_a)))
    return Estimate(p, float(np.linalg.cond(w)), sigma, weighted, std)


def away_from_reversals(v: NDArray, a: NDArray, window: float, sign_velocity: float = 0.02) -> NDArray[np.bool_]:
    """Samples (and joints) whose velocity cannot change sign within half the smoothing ``window``.

    Near a reversal the smoothed torque holds a smeared Coulomb step, sign(q_dot) averaged over the window,
    while the regressor takes the sign of the smoothed velocity: the two disagree by up to 2 F_c there, and
    a fit through those rows biases the friction and the inertias that correlate with it. (Offline, with
    exact torques, this took the base parameters' median error from 9 % to about 1 %.)"""
    return np.abs(v) > np.abs(a) * window / 2 + 2 * sign_velocity


def variance_inflation(w: NDArray, weights: NDArray) -> NDArray[np.float64]:
    """Each column's variance inflation factor in the row-weighted least squares: how much its estimate's
    variance grows because the other columns can partly reproduce it (1: orthogonal to them)."""
    a = w * weights[:, None]
    return np.diag(np.linalg.pinv(a.T @ a)) * np.sum(a**2, axis=0)


def nmse(measured: NDArray, predicted: NDArray) -> NDArray[np.float64]:
    """Eq. 39 per joint, normalised so that 1 means "no better than predicting zero": sum (tau - tau_hat)^2 / sum tau^2.

    (The paper divides each squared error by |tau|, which is undefined where the torque crosses zero.)
    """
    return np.sum((measured - predicted) ** 2, axis=0) / np.maximum(np.sum(measured**2, axis=0), 1e-12)


def consistent_full_parameters(base: BaseParameters, base_values: NDArray, prior: NDArray) -> NDArray[np.float64]:
    """A full parameter vector with exactly these base values, as close to ``prior`` (the nominal model) as possible."""
    k = base.matrix()
    return prior + np.linalg.pinv(k) @ (base_values - k @ prior)
