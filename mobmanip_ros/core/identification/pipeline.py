"""From recorded joint positions and torques to identified base parameters and a loadable model (§4.1).

Positions are differentiated with a zero-phase Savitzky-Golay filter (velocity, acceleration); the
torques get the same smoothing. How a recorded torque lines up with the positions depends on the drive
and the transport (the one applied from that sample on, or the one that just acted), so the shift is
estimated: the torques are moved by fractions of a sample in [-1, 1] and the shift with the smallest
training residual is kept (W does not depend on it, so this costs a few solves). The first
``train_fraction`` of the samples is fitted (OLS, then WLS),
the rest is held out for Eq. 39's NMSE. Refuses, with the reason, data too short or too poorly
excited to trust (cond(W) above ``max_condition``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.estimation import (
    BaseParameters,
    Estimate,
    base_parameters,
    consistent_full_parameters,
    differentiate,
    full_parameters,
    least_squares,
    nmse,
    smooth,
    stacked_regressor,
)

MIN_SAMPLES = 200


class IdentificationError(ValueError):
    """The data cannot give trustworthy parameters; the message says why."""


@dataclass(frozen=True)
class IdentificationResult:
    base: BaseParameters
    ols: Estimate
    wls: Estimate
    nmse_train: NDArray[np.float64]
    nmse_test: NDArray[np.float64]
    full: NDArray[np.float64]                  # 66 inertial + 6 viscous + 6 Coulomb
    time_test: NDArray[np.float64]
    measured_test: NDArray[np.float64]         # smoothed torques, held-out part
    predicted_test: NDArray[np.float64]
    torque_shift: float                        # samples the torques were moved to line up with the positions

    def arm(self, nominal: ArmDynamics) -> ArmDynamics:
        n = nominal.n
        return nominal.with_parameters(self.full[:11 * n], self.full[11 * n:12 * n], self.full[12 * n:])


def identify(time: NDArray, position: NDArray, torque: NDArray, nominal: ArmDynamics,
             train_fraction: float = 0.7, max_condition: float = 1e4, window: float = 0.25) -> IdentificationResult:
    """Identify the arm's base parameters from uniformly sampled (time, position, torque)."""
    time, position, torque = (np.asarray(x, float) for x in (time, position, torque))
    n = nominal.n
    if position.ndim != 2 or position.shape[1] != n or torque.shape != position.shape:
        raise IdentificationError(f"need positions and torques of {n} joints per sample, got {position.shape} "
                                  f"and {torque.shape}")
    if len(time) < MIN_SAMPLES:
        raise IdentificationError(f"only {len(time)} samples; identification needs at least {MIN_SAMPLES}")
    steps = np.diff(time)
    dt = float(np.median(steps))
    if dt <= 0 or np.max(np.abs(steps - dt)) > 0.5 * dt:
        raise IdentificationError(f"samples are not uniform in time (median step {dt:.4f} s, worst "
                                  f"{np.max(np.abs(steps - dt)):.4f} s off); resample first")
    q, qd, qdd = differentiate(position, dt, window)
    edge = int(np.ceil(window / dt)) + 1
    split = int(train_fraction * len(time))
    train, test = slice(edge, split), slice(split, len(time) - edge)
    base = base_parameters(nominal)
    w_train = base.reduce(stacked_regressor(nominal, q[train], qd[train], qdd[train]))
    condition = float(np.linalg.cond(w_train))
    if condition > max_condition:
        raise IdentificationError(f"cond(W) = {condition:.3g} > {max_condition:.3g}: the excitation leaves "
                                  "parameters unobservable; use an optimised excitation")
    tau, shift = _aligned_torque(time, torque, dt, window, w_train, train, n)
    ols = least_squares(w_train, tau[train], n, weighted=False)
    wls = least_squares(w_train, tau[train], n, weighted=True)
    w_test = base.reduce(stacked_regressor(nominal, q[test], qd[test], qdd[test]))
    predicted = (w_test @ wls.parameters).reshape(-1, n)
    full = consistent_full_parameters(base, wls.parameters, full_parameters(nominal))
    return IdentificationResult(base, ols, wls, nmse(tau[train], (w_train @ wls.parameters).reshape(-1, n)),
                                nmse(tau[test], predicted), full, time[test], tau[test], predicted, shift)


def _aligned_torque(time: NDArray, torque: NDArray, dt: float, window: float, w_train: NDArray, train: slice,
                    n: int, shifts: NDArray | None = None) -> tuple[NDArray, float]:
    """Smoothed torques shifted by the fraction of a sample that fits the model best, and that shift."""
    best = None
    for shift in np.linspace(-1.0, 1.0, 9) if shifts is None else shifts:
        moved = np.column_stack([np.interp(time + shift * dt, time, torque[:, j]) for j in range(n)])
        tau = smooth(moved, dt, window)
        residual = float(np.sum((w_train @ least_squares(w_train, tau[train], n, weighted=False).parameters
                                 - tau[train].reshape(-1)) ** 2))
        if best is None or residual < best[0]:
            best = (residual, tau, float(shift))
    return best[1], best[2]
