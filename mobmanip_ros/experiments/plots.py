"""The experiments' figures (PNG), after the paper's Fig. 7-15.

* ``path``: desired and actual TCP and platform paths seen from above (Fig. 7, 14), slip marked;
* ``error``: TCP error per axis over time, slip windows shaded (Fig. 15);
* ``wheels``: per-wheel torque (total and the model's feed-forward) and speed (reference and measured)
  (Fig. 8-9);
* ``arm``: per-joint torque and speed, likewise (Fig. 10-11);
* ``feedforward``: per joint, the feed-forward torque next to the sliding-mode torque (Fig. 12-13).
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mobmanip_ros.experiments.metrics import AXES, N_WHEELS
from mobmanip_ros.experiments.runner import CaseResult

WHEELS = ("A (front left)", "B (rear left)", "C (rear right)", "D (front right)")
COLOURS = ("tab:green", "tab:orange", "tab:blue", "tab:purple")


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _shade_slip(ax, result: CaseResult) -> None:
    t, active = result.log["time"], np.any(result.log["slip"] > 0.5, axis=1)
    if active.any():
        ax.fill_between(t, 0, 1, where=active, color="0.85", transform=ax.get_xaxis_transform(), lw=0,
                        label="slip 0.8")


def plot_path(results: Sequence[CaseResult], path: Path, title: str) -> None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 6))
    first = results[0].log
    ax.plot(first["tcp_desired"][:, 0], first["tcp_desired"][:, 1], color="tab:red", lw=2.5, label="TCP desired")
    ax.plot(first["base_desired"][:, 0], first["base_desired"][:, 1], color="tab:red", lw=1, ls=":",
            label="platform desired")
    for r, colour in zip(results, COLOURS, strict=False):
        log = r.log
        ax.plot(log["tcp_true"][:, 0], log["tcp_true"][:, 1], color=colour, lw=1, label=f"TCP, {r.case.variant.label}")
        ax.plot(log["base_true"][:, 0], log["base_true"][:, 1], color=colour, lw=0.8, ls="--",
                label=f"platform, {r.case.variant.label}")
        if r.case.variant.localisation == "odometry":
            ax.plot(log["base_estimate"][:, 0], log["base_estimate"][:, 1], color=colour, lw=0.8, ls="-.",
                    label="platform, wheel odometry's estimate")
        slipping = np.any(log["slip"] > 0.5, axis=1)
        if slipping.any():
            ax.plot(log["base_true"][slipping, 0], log["base_true"][slipping, 1], ".", color="0.4", ms=1)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, odom)")
    ax.set_ylabel("y (m, odom)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_error(results: Sequence[CaseResult], path: Path, title: str) -> None:
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, ax in enumerate(axes):
        _shade_slip(ax, results[0])
        for r, colour in zip(results, COLOURS, strict=False):
            error = 1e3 * (r.log["tcp_true"][:, i] - r.log["tcp_desired"][:, i])
            ax.plot(r.log["time"], error, color=colour, lw=0.8, label=r.case.variant.label)
        ax.set_ylabel(f"{AXES[i]} error (mm)")
        ax.grid(alpha=0.3)
    axes[0].set_title(title, fontsize=10)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _actuator_grid(result: CaseResult, columns: slice, names: Sequence[str], path: Path, title: str,
                   quantity: str) -> None:
    plt = _pyplot()
    log = result.log
    n = len(names)
    fig, axes = plt.subplots((n + 1) // 2, 2, figsize=(11, 2.2 * ((n + 1) // 2) + 0.6), sharex=True)
    for k, ax in enumerate(axes.flat[:n]):
        j = columns.start + k
        _shade_slip(ax, result)
        if quantity == "torque":
            ax.plot(log["time"], log["torque"][:, j], color="tab:blue", lw=0.6, label="applied")
            ax.plot(log["time"], log["feedforward"][:, j], color="tab:red", lw=1.2, label="model (feed-forward)")
            ax.set_ylabel("N m")
        else:
            ax.plot(log["time"], log["velocity"][:, j], color="tab:blue", lw=0.6, label="measured")
            ax.plot(log["time"], log["reference_velocity"][:, j], color="tab:red", lw=1.2, label="reference")
            ax.set_ylabel("rad/s")
        ax.set_title(names[k], fontsize=9)
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_wheels(result: CaseResult, folder: Path, stem: str, title: str) -> list[Path]:
    out = [folder / f"{stem}_wheel_torque.png", folder / f"{stem}_wheel_speed.png"]
    _actuator_grid(result, slice(0, N_WHEELS), WHEELS, out[0], f"{title}: wheel torque", "torque")
    _actuator_grid(result, slice(0, N_WHEELS), WHEELS, out[1], f"{title}: wheel speed", "speed")
    return out


def plot_arm(result: CaseResult, joint_names: Sequence[str], folder: Path, stem: str, title: str) -> list[Path]:
    out = [folder / f"{stem}_arm_torque.png", folder / f"{stem}_arm_speed.png"]
    _actuator_grid(result, slice(N_WHEELS, N_WHEELS + 6), joint_names, out[0], f"{title}: arm torque", "torque")
    _actuator_grid(result, slice(N_WHEELS, N_WHEELS + 6), joint_names, out[1], f"{title}: arm speed", "speed")
    return out


def plot_feedforward(result: CaseResult, joint_names: Sequence[str], path: Path, title: str) -> None:
    plt = _pyplot()
    log = result.log
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True)
    for k, ax in enumerate(axes.flat):
        j = N_WHEELS + k
        ax.plot(log["time"], log["feedforward"][:, j], color="tab:red", lw=1.2, label="feed-forward (model)")
        ax.plot(log["time"], log["feedback"][:, j], color="tab:green", lw=0.7, label="sliding mode")
        ax.plot(log["time"], log["torque"][:, j], color="0.3", lw=0.5, ls=":", label="applied")
        ax.set_title(joint_names[k], fontsize=9)
        ax.set_ylabel("N m")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
