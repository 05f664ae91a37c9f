"""From recorded joint positions and torques to identified base parameters and a loadable model (§4.1).

Positions are differentiated with a zero-phase Savitzky-Golay filter (velocity, acceleration); the
torques get the same smoothing. How a recorded torque lines up with the positions depends on the drive
and the transport (the one applied from that sample on, or the one that just acted), so the shift is
estimated: the torques are moved by fractions of a sample in [-1, 1] and the shift with the smallest
training residual is kept (W does not depend on it, so this costs a few solves).

A run of several periods of a known excitation (Eq. 34, periodic) is cut into whole periods, as in
Swevers et al. (IEEE Trans. Robot. Autom. 13, 1997): the first ``count - held_out`` are averaged sample by
sample (the noise falls with their number, the motion does not) and fitted; the last ``held_out`` are
averaged alike and predicted for Eq. 39's NMSE. A held-out period covers the same states as the training ones,
so the NMSE measures the model and the noise, not an extrapolation to states the fit never saw (holding
out the tail of a single period did that: its NMSE said more about where it was cut than about the
model). Without an excitation, the first ``train_fraction`` of the samples is fitted and the rest held out.

Rows where a joint's velocity may change sign inside the smoothing window are left out of the fit
(``estimation.away_from_reversals``): there the smoothed torque holds a smeared Coulomb step the
regressor cannot reproduce. The NMSE is computed on every held-out row.

Beyond the base parameters each joint gets a constant torque: Eq. 38's offset B_id, whose error shows
in the measured effort as a constant the dynamics cannot produce (on the shoulder pan, which carries no
gravity, it is a third of the signal). It is reported, and left out of the model: it is in the
measurement, not in the arm. When the drives report currents whose Eq. 38 is not trusted,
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
    away_from_reversals,
    base_parameters,
    consistent_full_parameters,
    differentiate,
    full_parameters,
    least_squares,
    nmse,
    smooth,
    stacked_regressor,
    variance_inflation,
)
from mobmanip_ros.core.identification.excitation import FourierExcitation

MIN_SAMPLES = 200
MAX_TRACKING_RMS = 0.05
"""rad: a period the arm followed worse than this is not averaged with the others."""
MAX_TORQUE_SPREAD = 10.0
"""N m: a period whose torque leaves the periods' median by more than this somewhere was not the same run. On the
fake hardware under excite: up to 3.1 in a period the PID settles over, 26 in one with a stale-state brake."""
MAX_GAP = 5.0
"""Sample steps: a longer gap in a period's recording (the recording or the run stalled) drops the period. The
one-process composition (``excite``, 100 Hz) records gaps of up to 3.4 steps in a quiet run, which its controller
tracks through (its ``max_sample_gap`` is 4.5); resampled across 5 steps, q leaves the chord by at most
h^2 |q_ddot| / 8, 0.3 mrad per rad/s^2 at 100 Hz, far below the PID's 15-22 mrad tracking error there."""


class IdentificationError(ValueError):
    """The data cannot give trustworthy parameters; the message says why."""


Motion = tuple[NDArray, NDArray, NDArray]
"""q, q_dot, q_dd, one row per sample."""


@dataclass(frozen=True)
class IdentificationResult:
    base: BaseParameters
    ols: Estimate                              # parameters: the base parameters, then one offset per joint
    wls: Estimate
    nmse_train: NDArray[np.float64]
    nmse_test: NDArray[np.float64]
    full: NDArray[np.float64]                  # 66 inertial + 6 viscous + 6 Coulomb
    time_test: NDArray[np.float64]
    motion_test: Motion                        # q, q_dot, q_dd of the held-out rows
    measured_test: NDArray[np.float64]         # smoothed torques, held-out part
    predicted_test: NDArray[np.float64]
    torque_shift: float                        # samples the torques were moved to line up with the positions
    condition_number: float                    # cond(W) of the base regressor (Eq. 37), the offsets left out
    periods: tuple[int, int]                   # whole periods (averaged and fitted, held out); (0, 0): time split
    dropped_periods: int
    offset_identified: NDArray[np.bool_]       # joints whose Eq. 38 offset the data could tell from the dynamics

    @property
    def offsets(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Eq. 38's offset error per joint as the efforts show it (N m), and its standard deviation (NaN: not
        identified, taken as 0)."""
        value, std = np.zeros(self.offset_identified.size), np.full(self.offset_identified.size, np.nan)
        value[self.offset_identified] = self.wls.parameters[self.base.rank:]
        std[self.offset_identified] = self.wls.std[self.base.rank:]
        return value, std

    def arm(self, nominal: ArmDynamics) -> ArmDynamics:
        n = nominal.n
        return nominal.with_parameters(self.full[:11 * n], self.full[11 * n:12 * n], self.full[12 * n:])


@dataclass(frozen=True)
class _Split:
    """The fitted and the held-out rows of one run; ``torques`` cuts and smooths a torque signal the same way."""

    train: Motion
    test: Motion
    time_test: NDArray[np.float64]
    torques: Callable[[NDArray], tuple[NDArray, NDArray]]
    dt: float                                  # s between the rows
    periods: tuple[int, int]
    dropped: int = 0                           # periods left out (a gap in the recording, or off the excitation)


def _check_shapes(time: NDArray, position: NDArray, signal: NDArray, n: int) -> None:
    if position.ndim != 2 or position.shape[1] != n or signal.shape != position.shape:
        raise IdentificationError(f"need positions and torques of {n} joints per sample, got {position.shape} "
                                  f"and {signal.shape}")
    if len(time) < MIN_SAMPLES:
        raise IdentificationError(f"only {len(time)} samples; identification needs at least {MIN_SAMPLES}")
    if np.any(np.diff(time) <= 0):
        raise IdentificationError("sample times must increase")


def _uniform_step(time: NDArray, position: NDArray, signal: NDArray, n: int) -> float:
    _check_shapes(time, position, signal, n)
    steps = np.diff(time)
    dt = float(np.median(steps))
    if dt <= 0 or np.max(np.abs(steps - dt)) > 0.5 * dt:
        raise IdentificationError(f"samples are not uniform in time (median step {dt:.4f} s, worst "
                                  f"{np.max(np.abs(steps - dt)):.4f} s off); resample first")
    return dt


def _resample(time: NDArray, signal: NDArray, grid: NDArray) -> NDArray:
    return np.column_stack([np.interp(grid, time, signal[:, j]) for j in range(signal.shape[1])])


def _time_split(time: NDArray, position: NDArray, dt: float, train_fraction: float, window: float) -> _Split:
    """The first ``train_fraction`` of the samples fitted, the rest held out (edges of the filter dropped)."""
    q, qd, qdd = differentiate(position, dt, window)
    edge = int(np.ceil(window / dt)) + 1
    train, test = slice(edge, int(train_fraction * len(time))), slice(int(train_fraction * len(time)), len(time) - edge)

    def torques(signal: NDArray) -> tuple[NDArray, NDArray]:
        smoothed = smooth(signal, dt, window)
        return smoothed[train], smoothed[test]
    return _Split((q[train], qd[train], qdd[train]), (q[test], qd[test], qdd[test]), time[test], torques, dt, (0, 0))


def locate_excitation(time: NDArray, position: NDArray, excitation: FourierExcitation) -> float:
    """The time at which the excitation's first period starts in a run: the start that lines Eq. 34's q(t) up
    with the measured positions best, moved back by the most whole periods after which a period still lines up
    within ``MAX_TRACKING_RMS`` (the periods repeat; which of them to keep is ``_period_split``'s to judge).
    Not "as well as the best one": a controller that settles over the first period tracks it worse (twice the
    mean square error of the third on the fake hardware), and a start found a period late loses a period."""
    period, dt = excitation.period, float(np.median(np.diff(time)))
    phase = np.arange(0.0, period, dt)
    reference = excitation.sample(phase)[0]

    def cost(starts: NDArray) -> NDArray:
        grid = (starts[:, None] + phase[None, :]).ravel()
        moved = _resample(time, position, grid).reshape(starts.size, phase.size, -1)
        return np.mean((moved - reference) ** 2, axis=(1, 2))

    coarse = np.arange(time[0], time[-1] - period + dt / 2, 4 * dt)
    if not coarse.size:
        raise IdentificationError(f"the run has no whole period of the {period:.1f} s excitation")
    best = float(coarse[int(np.argmin(cost(coarse)))])
    earlier = best - period * np.arange(int((best - time[0]) // period), 0, -1)
    lined_up = earlier[cost(earlier) <= MAX_TRACKING_RMS ** 2] if earlier.size else earlier
    first = float(lined_up[0]) if lined_up.size else best
    fine = np.arange(max(time[0], first - 4 * dt), min(first + 4 * dt, time[-1] - period) + dt / 4, dt / 4)
    return float(fine[int(np.argmin(cost(fine)))])


def _period_split(time: NDArray, position: NDArray, torque: NDArray, excitation: FourierExcitation, held_out: int,
                  window: float) -> _Split:
    """Whole periods: the first ones averaged and fitted, the last ``held_out`` averaged and predicted.

    A period is dropped when the recording has a gap in it (more than ``MAX_GAP`` samples: the run stalled),
    the arm was more than ``MAX_TRACKING_RMS`` off the excitation (averaging assumes the same motion), or, of
    three or more, its torque left the periods' median by more than ``MAX_TORQUE_SPREAD`` (the drives idle on
    the brakes for a moment: the motion barely changes, the torque that held it is not in the effort)."""
    dt = float(np.median(np.diff(time)))
    start, period = locate_excitation(time, position, excitation), excitation.period
    rows = int(round(period / dt))
    step = period / rows
    phase = np.arange(rows) * step
    reference = excitation.sample(phase)[0]
    kept, dropped = [], []
    for k in range(int(np.floor((time[-1] - start) / period + 1e-9))):
        inside = time[(time >= start + k * period - dt) & (time <= start + (k + 1) * period + dt)]
        off = float(np.sqrt(np.mean((_resample(time, position, start + k * period + phase) - reference) ** 2)))
        gap = float(np.max(np.diff(inside))) / dt if inside.size > 1 else np.inf
        (kept if gap <= MAX_GAP and off <= MAX_TRACKING_RMS else dropped).append(k)
    if len(kept) >= 3:
        efforts = np.stack([_resample(time, torque, start + k * period + phase) for k in kept])
        spread = np.abs(efforts - np.median(efforts, axis=0)).max(axis=(1, 2))
        dropped += [k for k, s in zip(kept, spread, strict=True) if s > MAX_TORQUE_SPREAD]
        kept = [k for k, s in zip(kept, spread, strict=True) if s <= MAX_TORQUE_SPREAD]
    if len(kept) < held_out + 1:
        raise IdentificationError(
            f"{len(kept)} usable whole period(s) of the {period:.1f} s excitation ({len(dropped)} dropped: a gap "
            f"in the recording or the arm more than {MAX_TRACKING_RMS} rad off it), need at least {held_out + 1} "
            f"({held_out} held out): play more (excite --periods), on a less loaded machine, or split one "
            "period in time (identify --time-split)")
    fitted = len(kept) - held_out

    def cut(signal: NDArray) -> NDArray:
        return np.stack([_resample(time, signal, start + k * period + phase) for k in kept])

    q = cut(position)
    train = differentiate(q[:fitted].mean(axis=0), step, window, periodic=True)
    test = differentiate(q[fitted:].mean(axis=0), step, window, periodic=True)

    def torques(signal: NDArray) -> tuple[NDArray, NDArray]:
        c = cut(signal)
        return (smooth(c[:fitted].mean(axis=0), step, window, periodic=True),
                smooth(c[fitted:].mean(axis=0), step, window, periodic=True))
    return _Split(train, test, start + kept[fitted] * period + phase, torques, step, (fitted, held_out), len(dropped))


MAX_OFFSET_INFLATION = 100.0
"""An offset whose variance inflation exceeds this (severe collinearity) is too collinear with the dynamics to tell
apart from them (a shoulder's constant competes with its gravity: 200-7000 here), and is left at drives.yaml's
Eq. 38. (At 10, the textbook's milder bound, wrist 2's 0.14 N m offset was left out and pushed its rotor inertia
to five times the truth.)"""


def _offset_regressor(nominal: ArmDynamics, base: BaseParameters, motion: Motion, offsets: NDArray
                      ) -> NDArray[np.float64]:
    """W_min of Eq. 32 for ``motion``, with a column of ones for the torque offset of each joint in ``offsets``."""
    w = base.reduce(stacked_regressor(nominal, *motion))
    return np.hstack([w, np.tile(np.eye(nominal.n)[:, offsets], (w.shape[0] // nominal.n, 1))])


def identify(time: NDArray, position: NDArray, torque: NDArray, nominal: ArmDynamics,
             excitation: FourierExcitation | None = None, held_out: int = 1, train_fraction: float = 0.7,
             max_condition: float = 1e4, window: float = 0.25) -> IdentificationResult:
    """Identify the arm's base parameters from (time, position, torque): whole periods of ``excitation`` when
    given (``held_out`` of them held out; the samples need not be uniform), else a split at ``train_fraction``
    of uniform samples."""
    time, position, torque = (np.asarray(x, float) for x in (time, position, torque))
    n = nominal.n
    base = base_parameters(nominal)
    if excitation is None:
        dt = _uniform_step(time, position, torque, n)
        split = _time_split(time, position, dt, train_fraction, window)
    else:
        _check_shapes(time, position, torque, n)
        dt = float(np.median(np.diff(time)))
        split = _period_split(time, position, torque, excitation, held_out, window)
    offsets = np.ones(n, bool)
    w_train = _offset_regressor(nominal, base, split.train, offsets)
    condition = float(np.linalg.cond(w_train[:, :base.rank]))
    if condition > max_condition:
        raise IdentificationError(f"cond(W) = {condition:.3g} > {max_condition:.3g}: the excitation leaves "
                                  "parameters unobservable; use an optimised excitation")
    keep = away_from_reversals(split.train[1], split.train[2], window)
    shifts = [(_shifted(time, torque, dt, s), float(s)) for s in SHIFTS]
    moved, shift = min(shifts, key=lambda c: _fit_residual(w_train, split.torques(c[0])[0], n, keep))
    tau_train, tau_test = split.torques(moved)
    first = least_squares(w_train, tau_train, n, weighted=True, keep=keep)
    rows = keep.reshape(-1)
    inflation = variance_inflation(w_train[rows], 1.0 / first.residual_std[np.tile(np.arange(n), len(tau_train))[rows]])
    offsets = inflation[base.rank:] <= MAX_OFFSET_INFLATION
    w_train = _offset_regressor(nominal, base, split.train, offsets)
    correlated = max(1, int(round(window / split.dt)))
    ols = least_squares(w_train, tau_train, n, weighted=False, correlated_samples=correlated, keep=keep)
    wls = least_squares(w_train, tau_train, n, weighted=True, correlated_samples=correlated, keep=keep)
    predicted = (_offset_regressor(nominal, base, split.test, offsets) @ wls.parameters).reshape(-1, n)
    full = consistent_full_parameters(base, wls.parameters[:base.rank], full_parameters(nominal))
    return IdentificationResult(base, ols, wls, nmse(tau_train, (w_train @ wls.parameters).reshape(-1, n)),
                                nmse(tau_test, predicted), full, split.time_test, split.test, tau_test, predicted,
                                shift, condition, split.periods, split.dropped, offsets)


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
            dt = _uniform_step(time, position, current, nominal.n)
            split = _time_split(time, position, dt, train_fraction, window)
            w = base.reduce(stacked_regressor(nominal, *split.train))
            if np.linalg.cond(w) > max_condition:
                raise IdentificationError(f"cond(W) = {np.linalg.cond(w):.3g} > {max_condition:.3g}: the excitation "
                                          "leaves parameters unobservable; use an optimised excitation")
        except IdentificationError as exc:
            raise IdentificationError(f"run {label}: {exc}") from exc
        runs.append((time, dt, split, w))
        currents.append(current)
    (_, dt_a, split_a, w_a), (_, _, split_b, w_b) = runs
    payload = (stacked_regressor(nominal, *split_b.train) @ delta).reshape(-1, nominal.n)

    def solve(shift: float) -> DriveCalibration:
        moved = [split.torques(_shifted(time, c, dt, shift))[0] for (time, dt, split, _), c in zip(runs, currents,
                                                                                                  strict=True)]
        return calibrate_drives(w_a, moved[0], w_b, moved[1], payload,
                                correlated_samples=max(1, int(round(window / dt_a))))

    fits = [solve(s) for s in SHIFTS]
    best = min(fits, key=lambda f: float(np.sum(f.residual_std ** 2)))
    if np.any(best.torque_constant <= 0):
        raise IdentificationError(f"torque constants came out non-positive ({best.torque_constant}): the payload "
                                  "run does not fix the scale; use a heavier payload or a longer excitation")
    return best


SHIFTS = np.linspace(-1.0, 1.0, 9)
"""Fractions of a sample the torques are moved by when lining them up with the positions."""


def _shifted(time: NDArray, signal: NDArray, dt: float, shift: float) -> NDArray:
    """``signal`` moved by ``shift`` samples (positive: later samples to earlier times)."""
    return _resample(time, signal, time + shift * dt)


def _fit_residual(w: NDArray, tau: NDArray, n: int, keep: NDArray | None = None) -> float:
    fit = least_squares(w, tau, n, weighted=False, keep=keep)
    rows = slice(None) if keep is None else keep.reshape(-1)
    return float(np.sum((w[rows] @ fit.parameters - tau.reshape(-1)[rows]) ** 2))
