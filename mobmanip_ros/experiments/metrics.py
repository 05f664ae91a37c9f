"""The figures of merit of a run (issue 6's table), from a ``LoopLog``'s arrays.

* TCP error: true TCP minus the trajectory's desired TCP, per axis (m).
* Arm joint error: measured minus the planner's reference joint positions, RMS over the arm (mrad): the
  torque loop's own error (the planner's lag is common to all laws; under slip the reference's own
  platform pose drifts, so a TCP-level loop error would mislead).
* Settling time: from the start until the TCP error norm stays below ``settle_threshold`` for good.
* RMS torque, arm and wheels (N m).
* Chattering index: the torque's total variation per second, sum over the arm joints of
  sum_k |tau_k - tau_(k-1)| / T (N m/s); a smooth torque has little, chatter a lot.
* Under slip windows (ratio > 0.5): the TCP error and the wheel-speed tracking error inside and outside
  them, and the recovery time: the longest, over the windows, of the time from a window's end until
  the TCP error stays under ``settle_threshold`` (until the next window or the end of the run).
* Energy: the mechanical work the ten actuators deliver or absorb, integral of sum_i |tau_i q_dot_i| dt (J)
  (drives that do not regenerate spend energy either way).
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

N_WHEELS = 4
AXES = ("x", "y", "z")


def settling_time(time: NDArray, error_norm: NDArray, threshold: float) -> float:
    """Seconds from the start until ``error_norm`` stays below ``threshold``; NaN if it never does."""
    above = np.nonzero(error_norm >= threshold)[0]
    if above.size == 0:
        return 0.0
    if above[-1] == len(time) - 1:
        return float("nan")
    return float(time[above[-1] + 1] - time[0])


def chattering_index(time: NDArray, torque: NDArray) -> float:
    """Total variation of ``torque`` (rows in time) per second, summed over its columns (N m/s)."""
    duration = float(time[-1] - time[0])
    return float(np.sum(np.abs(np.diff(torque, axis=0))) / duration) if duration > 0 else 0.0


def energy(time: NDArray, torque: NDArray, velocity: NDArray) -> float:
    """Integral of sum |tau q_dot| dt over the run (J), by the rectangle rule at the control period."""
    dt = np.diff(time, append=time[-1] + (time[-1] - time[-2] if len(time) > 1 else 0.0))
    return float(np.sum(np.abs(torque * velocity) * dt[:, None]))


def run_metrics(log: dict[str, NDArray], settle_threshold: float = 0.01) -> dict[str, float]:
    """The table's row for one run (see the module docstring)."""
    t = log["time"]
    error = log["tcp_true"] - log["tcp_desired"]
    torque = log["torque"]
    row: dict[str, float] = {}
    for i, axis in enumerate(AXES):
        row[f"rms_{axis}_mm"] = 1e3 * float(np.sqrt(np.mean(error[:, i] ** 2)))
    for i, axis in enumerate(AXES):
        row[f"max_{axis}_mm"] = 1e3 * float(np.max(np.abs(error[:, i])))
    row["rms_tcp_mm"] = 1e3 * float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
    row["rms_arm_joint_error_mrad"] = 1e3 * float(np.sqrt(np.mean(log["joint_error"][:, N_WHEELS:] ** 2)))
    row["settling_s"] = settling_time(t, np.linalg.norm(error, axis=1), settle_threshold)
    row["rms_torque_arm_Nm"] = float(np.sqrt(np.mean(torque[:, N_WHEELS:] ** 2)))
    row["rms_torque_wheels_Nm"] = float(np.sqrt(np.mean(torque[:, :N_WHEELS] ** 2)))
    row["chattering_Nm_per_s"] = chattering_index(t, torque[:, N_WHEELS:])
    row["energy_J"] = energy(t, torque, log["velocity"])
    row.update(slip_metrics(log, settle_threshold))
    return row


def slip_metrics(log: dict[str, NDArray], settle_threshold: float = 0.01) -> dict[str, float]:
    """Inside / outside the slip windows, and the recovery after them (empty without windows)."""
    slipping = np.any(log["slip"] > 0.5, axis=1)
    if not slipping.any() or slipping.all():
        return {}
    t = log["time"]
    error = np.linalg.norm(log["tcp_true"] - log["tcp_desired"], axis=1)
    wheel_error = log["velocity"][:, :N_WHEELS] - log["reference_velocity"][:, :N_WHEELS]
    ends = np.nonzero(slipping[:-1] & ~slipping[1:])[0] + 1
    starts = np.nonzero(~slipping[:-1] & slipping[1:])[0] + 1
    recovery = []
    for end in ends:
        later = starts[starts > end]
        stop = int(later[0]) if later.size else len(t)
        above = np.nonzero(error[end:stop] >= settle_threshold)[0]
        if above.size == 0:
            recovery.append(0.0)
        elif end + above[-1] == stop - 1:
            recovery.append(float("nan"))        # not settled before the next window or the end
        else:
            recovery.append(float(t[end + above[-1] + 1] - t[end]))
    return {"rms_tcp_in_slip_mm": 1e3 * float(np.sqrt(np.mean(error[slipping] ** 2))),
            "rms_tcp_no_slip_mm": 1e3 * float(np.sqrt(np.mean(error[~slipping] ** 2))),
            "wheel_speed_rms_in_slip": float(np.sqrt(np.mean(wheel_error[slipping] ** 2))),
            "wheel_speed_rms_no_slip": float(np.sqrt(np.mean(wheel_error[~slipping] ** 2))),
            "recovery_s": max(recovery) if recovery else float("nan")}
