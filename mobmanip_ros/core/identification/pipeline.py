"""From recorded joint positions and torques to identified base parameters and a loadable model (§4.1).

Positions are differentiated with a zero-phase Savitzky-Golay filter (velocity, acceleration); the
torques get the same smoothing. How a recorded torque lines up with the positions depends on the drive
and the transport (the one applied from that sample on, or the one that just acted), so the shift is
estimated: the torques are moved by fractions of a sample in [-1, 1] and the shift with the smallest
training residual is kept (W does not depend on it, so this costs a few solves). The first
``train_fraction`` of the samples is fitted (OLS, then WLS),
the rest is held out for Eq. 39's NMSE. When the drives report currents whose Eq. 38 is not trusted,
``calibrate_currents`` first finds K_id and B_id from a second run with a known payload. Refuses, with
the reason, data too short or too poorly excited to trust (cond(W) above ``max_condition``).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.current_calibration import (
    DriveCalibration,
    calibrate_drives,
    payload_parameter_change,
)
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


@dataclass(frozen=True)
class _Prepared:
    """One run, differentiated, with its training and held-out rows and its base regressor."""

    time: NDArray[np.float64]
    dt: float
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    train: slice
    test: slice
    w_train: NDArray[np.float64]


def _prepare(time: NDArray, position: NDArray, signal: NDArray, nominal: ArmDynamics, base: BaseParameters,
             train_fraction: float, max_condition: float, window: float) -> _Prepared:
    n = nominal.n
    if position.ndim != 2 or position.shape[1] != n or signal.shape != position.shape:
        raise IdentificationError(f"need positions and torques of {n} joints per sample, got {position.shape} "
                                  f"and {signal.shape}")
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
    w_train = base.reduce(stacked_regressor(nominal, q[train], qd[train], qdd[train]))
    condition = float(np.linalg.cond(w_train))
    if condition > max_condition:
        raise IdentificationError(f"cond(W) = {condition:.3g} > {max_condition:.3g}: the excitation leaves "
                                  "parameters unobservable; use an optimised excitation")
    return _Prepared(time, dt, q, qd, qdd, train, test, w_train)


def identify(time: NDArray, position: NDArray, torque: NDArray, nominal: ArmDynamics,
             train_fraction: float = 0.7, max_condition: float = 1e4, window: float = 0.25) -> IdentificationResult:
    """Identify the arm's base parameters from uniformly sampled (time, position, torque)."""
    time, position, torque = (np.asarray(x, float) for x in (time, position, torque))
    n = nominal.n
    base = base_parameters(nominal)
    run = _prepare(time, position, torque, nominal, base, train_fraction, max_condition, window)
    train, test = run.train, run.test
    w_train = run.w_train
    tau, shift = _best_shift(time, torque, run.dt, window, lambda s: _fit_residual(w_train, s[train], n))
    ols = least_squares(w_train, tau[train], n, weighted=False)
    wls = least_squares(w_train, tau[train], n, weighted=True)
    w_test = base.reduce(stacked_regressor(nominal, run.q[test], run.qd[test], run.qdd[test]))
    predicted = (w_test @ wls.parameters).reshape(-1, n)
    full = consistent_full_parameters(base, wls.parameters, full_parameters(nominal))
    return IdentificationResult(base, ols, wls, nmse(tau[train], (w_train @ wls.parameters).reshape(-1, n)),
                                nmse(tau[test], predicted), full, time[test], tau[test], predicted, shift)


def calibrate_currents(without: tuple[NDArray, NDArray, NDArray], with_payload: tuple[NDArray, NDArray, NDArray],
                       payload_mass: float, payload_com: NDArray, nominal: ArmDynamics, train_fraction: float = 0.7,
                       max_condition: float = 1e4, window: float = 0.25) -> DriveCalibration:
    """Eq. 38's K_id and B_id from two runs of (time, position, current): without and with a known payload.

    Both runs' currents get the same shift (one drive, one transport), chosen by the joint fit's residual.
    """
    if payload_mass <= 0:
        raise IdentificationError(f"the payload run needs a known payload mass > 0 kg, got {payload_mass}")
    base = base_parameters(nominal)
    delta = payload_parameter_change(nominal, payload_mass, payload_com)
    runs, currents = [], []
    for label, (time, position, current) in (("without payload", without), ("with payload", with_payload)):
        time, position, current = (np.asarray(x, float) for x in (time, position, current))
        try:
            runs.append(_prepare(time, position, current, nominal, base, train_fraction, max_condition, window))
        except IdentificationError as exc:
            raise IdentificationError(f"run {label}: {exc}") from exc
        currents.append(current)
    a, b = runs
    payload = (stacked_regressor(nominal, b.q[b.train], b.qd[b.train], b.qdd[b.train]) @ delta).reshape(-1, nominal.n)

    def solve(shift: float) -> DriveCalibration:
        moved = [_shifted(run.time, c, run.dt, window, shift)[run.train] for run, c in zip(runs, currents,
                                                                                           strict=True)]
        return calibrate_drives(a.w_train, moved[0], b.w_train, moved[1], payload,
                                correlated_samples=max(1, int(round(window / a.dt))))

    fits = [solve(s) for s in SHIFTS]
    best = min(fits, key=lambda f: float(np.sum(f.residual_std ** 2)))
    if np.any(best.torque_constant <= 0):
        raise IdentificationError(f"torque constants came out non-positive ({best.torque_constant}): the payload "
                                  "run does not fix the scale; use a heavier payload or a longer excitation")
    return best


SHIFTS = np.linspace(-1.0, 1.0, 9)
"""Fractions of a sample the torques are moved by when lining them up with the positions."""


def _shifted(time: NDArray, signal: NDArray, dt: float, window: float, shift: float) -> NDArray:
    moved = np.column_stack([np.interp(time + shift * dt, time, signal[:, j]) for j in range(signal.shape[1])])
    return smooth(moved, dt, window)


def _fit_residual(w: NDArray, tau: NDArray, n: int) -> float:
    return float(np.sum((w @ least_squares(w, tau, n, weighted=False).parameters - tau.reshape(-1)) ** 2))


def _best_shift(time: NDArray, signal: NDArray, dt: float, window: float,
                residual: Callable[[NDArray], float]) -> tuple[NDArray, float]:
    """The smoothed signal shifted by the fraction of a sample with the smallest ``residual``, and that shift."""
    candidates = [(_shifted(time, signal, dt, window, s), float(s)) for s in SHIFTS]
    return min(candidates, key=lambda c: residual(c[0]))
