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


def plot_path(results: Sequence[CaseResult], path: Path, title: str, zoom: float = 0.05) -> None:
    """Top view (left) and a close-up (right, +-``zoom`` m) where, in the horizontal plane, the run that strays
    furthest while staying within the close-up does so."""
    plt = _pyplot()
    fig, (ax, close) = plt.subplots(1, 2, figsize=(13, 6), gridspec_kw={"width_ratios": [1.4, 1]})
    first = results[0].log

    def planar_error(r: CaseResult) -> np.ndarray:
        return np.linalg.norm(r.log["tcp_true"][:, :2] - r.log["tcp_desired"][:, :2], axis=1)

    candidates = [r for r in results if planar_error(r).max() < zoom] or [results[0]]
    worst = max(candidates, key=lambda r: planar_error(r).max())
    k = int(np.argmax(planar_error(worst)))
    centre = first["tcp_desired"][k, :2]
    for axis in (ax, close):
        axis.plot(first["tcp_desired"][:, 0], first["tcp_desired"][:, 1], color="tab:red", lw=2.5,
                  label="TCP desired")
        axis.plot(first["base_desired"][:, 0], first["base_desired"][:, 1], color="tab:red", lw=1, ls=":",
                  label="platform desired")
        for r, colour in zip(results, COLOURS, strict=False):
            log = r.log
            axis.plot(log["tcp_true"][:, 0], log["tcp_true"][:, 1], color=colour, lw=1,
                      label=f"TCP, {r.case.variant.label}")
            axis.plot(log["base_true"][:, 0], log["base_true"][:, 1], color=colour, lw=0.8, ls="--",
                      label=f"platform, {r.case.variant.label}")
            if r.case.variant.localisation == "odometry":
                axis.plot(log["base_estimate"][:, 0], log["base_estimate"][:, 1], color=colour, lw=0.8, ls="-.",
                          label="platform, wheel odometry's estimate")
            slipping = np.any(log["slip"] > 0.5, axis=1)
            if slipping.any():
                axis.plot(log["base_true"][slipping, 0], log["base_true"][slipping, 1], ".", color="0.4", ms=1)
        axis.set_xlabel("x (m, odom)")
        axis.set_ylabel("y (m, odom)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="best")
    close.set_xlim(centre[0] - zoom, centre[0] + zoom)
    close.set_ylim(centre[1] - zoom, centre[1] + zoom)
    close.set_aspect("equal")
    close.set_title(f"close-up where {worst.case.variant.label} strays furthest (t = {first['time'][k]:.1f} s)",
                    fontsize=9)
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


Curve = tuple[str, str, float, str]
"""(log key, colour, line width, label) of one line in an actuator panel."""
TORQUE: tuple[Curve, ...] = (("torque", "tab:blue", 0.6, "applied"),
                             ("feedforward", "tab:red", 1.2, "model (feed-forward)"))
SPEED: tuple[Curve, ...] = (("velocity", "tab:blue", 0.6, "measured"),
                            ("reference_velocity", "tab:red", 1.2, "reference"))
SPLIT: tuple[Curve, ...] = (("feedforward", "tab:red", 1.2, "feed-forward (model)"),
                            ("feedback", "tab:green", 0.7, "sliding mode"), ("torque", "0.3", 0.5, "applied"))


def _actuator_grid(result: CaseResult, first: int, names: Sequence[str], curves: Sequence[Curve], unit: str,
                   path: Path, title: str) -> None:
    """One panel per actuator ``first`` .. ``first + len(names) - 1``, two columns."""
    plt = _pyplot()
    log = result.log
    rows = (len(names) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(11, 2.2 * rows + 0.6), sharex=True)
    for k, ax in enumerate(axes.flat[:len(names)]):
        _shade_slip(ax, result)
        for key, colour, width, label in curves:
            ax.plot(log["time"], log[key][:, first + k], color=colour, lw=width, label=label)
        ax.set_title(names[k], fontsize=9)
        ax.set_ylabel(unit)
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
    _actuator_grid(result, 0, WHEELS, TORQUE, "N m", out[0], f"{title}: wheel torque")
    _actuator_grid(result, 0, WHEELS, SPEED, "rad/s", out[1], f"{title}: wheel speed")
    return out


def plot_arm(result: CaseResult, joint_names: Sequence[str], folder: Path, stem: str, title: str) -> list[Path]:
    out = [folder / f"{stem}_arm_torque.png", folder / f"{stem}_arm_speed.png"]
    _actuator_grid(result, N_WHEELS, joint_names, TORQUE, "N m", out[0], f"{title}: arm torque")
    _actuator_grid(result, N_WHEELS, joint_names, SPEED, "rad/s", out[1], f"{title}: arm speed")
    return out


def plot_feedforward(result: CaseResult, joint_names: Sequence[str], path: Path, title: str) -> None:
    _actuator_grid(result, N_WHEELS, joint_names, SPLIT, "N m", path, title)
