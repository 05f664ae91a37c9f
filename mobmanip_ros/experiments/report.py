"""The experiments' tables: one row per run, printed and saved as CSV and Markdown."""
from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path

from mobmanip_ros.experiments.runner import CaseResult

COLUMNS = {
    "rms_x_mm": "RMS x (mm)", "rms_y_mm": "RMS y (mm)", "rms_z_mm": "RMS z (mm)",
    "max_x_mm": "max x (mm)", "max_y_mm": "max y (mm)", "max_z_mm": "max z (mm)",
    "rms_tcp_mm": "RMS TCP (mm)", "rms_arm_joint_error_mrad": "RMS arm joint error (mrad)",
    "settling_s": "settling (s)",
    "rms_torque_arm_Nm": "RMS arm torque (N m)", "rms_torque_wheels_Nm": "RMS wheel torque (N m)",
    "chattering_Nm_per_s": "chattering (N m/s)", "energy_J": "energy (J)",
    "rms_tcp_in_slip_mm": "RMS TCP in slip (mm)", "rms_tcp_no_slip_mm": "RMS TCP no slip (mm)",
    "wheel_speed_rms_in_slip": "wheel speed error in slip (rad/s)",
    "wheel_speed_rms_no_slip": "wheel speed error no slip (rad/s)", "recovery_s": "recovery (s)",
}


def _format(value: float) -> str:
    if math.isnan(value):
        return "never"
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


def write_table(results: Sequence[CaseResult], folder: Path, stem: str) -> str:
    """Write ``<stem>.csv`` and ``<stem>.md``; returns the Markdown table."""
    keys = [k for k in COLUMNS if all(k in r.metrics for r in results)]
    with open(folder / f"{stem}.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["run", "seed", "duration_s", *keys])
        for r in results:
            writer.writerow([r.case.variant.label, r.case.seed, r.case.duration, *(r.metrics[k] for k in keys)])
    lines = ["| run | " + " | ".join(COLUMNS[k] for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
    lines += ["| " + r.case.variant.label + " | " + " | ".join(_format(r.metrics[k]) for k in keys) + " |"
              for r in results]
    text = "\n".join(lines) + "\n"
    (folder / f"{stem}.md").write_text(text)
    return text
