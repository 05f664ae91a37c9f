"""The experiments' figures of merit against signals whose values are known in closed form."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mobmanip_ros.experiments.metrics import chattering_index, energy, run_metrics, settling_time, slip_metrics


def test_settling_time_is_when_the_error_stays_below_the_threshold() -> None:
    t = np.linspace(0, 10, 1001)
    error = np.exp(-t)                                  # below 0.01 from ln(100) = 4.605 s on
    assert settling_time(t, error, 0.01) == pytest.approx(math.log(100), abs=0.011)
    bump = error.copy()
    bump[800] = 0.5                                     # a late excursion resets it
    assert settling_time(t, bump, 0.01) == pytest.approx(8.01, abs=1e-9)
    assert math.isnan(settling_time(t, np.ones_like(t), 0.01))


def test_chattering_index_is_the_total_variation_per_second() -> None:
    t = np.linspace(0, 2, 20001)
    torque = np.column_stack([3.0 * np.sin(2 * np.pi * t), np.zeros_like(t)])   # TV of A sin over a period: 4A
    assert chattering_index(t, torque) == pytest.approx(12.0, rel=1e-4)
    chatter = np.column_stack([np.where(np.arange(t.size) % 2, 1.0, -1.0), np.zeros_like(t)])
    assert chattering_index(t, chatter) > 1e4


def test_energy_integrates_absolute_mechanical_power() -> None:
    t = np.arange(0, 5, 0.004)
    torque, velocity = np.full((t.size, 2), 2.0), np.column_stack([np.full(t.size, 3.0), np.full(t.size, -1.0)])
    assert energy(t, torque, velocity) == pytest.approx((6.0 + 2.0) * 5.0, rel=1e-9)


def synthetic_log(n: int = 2500, dt: float = 0.004):
    t = np.arange(n) * dt
    slip = np.zeros((n, 4))
    window = (t >= 2.0) & (t < 4.0)
    slip[window] = 0.8
    error = np.where(window, 0.05, 0.0) + np.where((t >= 4.0) & (t < 5.0), 0.05 * (5.0 - t), 0.0)
    desired = np.column_stack([t, np.zeros(n), np.ones(n)])
    velocity = np.zeros((n, 10))
    reference_velocity = np.zeros((n, 10))
    reference_velocity[window, :4] = 0.5
    return {"time": t, "tcp_desired": desired, "tcp_true": desired + np.column_stack([error, 0 * t, 0 * t]),
            "slip": slip, "velocity": velocity, "reference_velocity": reference_velocity,
            "torque": np.ones((n, 10)), "joint_error": np.full((n, 10), 1e-3)}


def test_slip_metrics_separate_inside_from_outside_and_time_the_recovery() -> None:
    log = synthetic_log()
    m = slip_metrics(log, 0.01)
    assert m["rms_tcp_in_slip_mm"] == pytest.approx(50.0)
    assert m["wheel_speed_rms_in_slip"] == pytest.approx(0.5) and m["wheel_speed_rms_no_slip"] == 0.0
    assert m["recovery_s"] == pytest.approx(0.8, abs=0.005)          # 0.05 (5 - t) < 0.01 from t = 4.8 s on
    lurch = synthetic_log()
    late = (lurch["time"] >= 6.0) & (lurch["time"] < 6.5)             # small in the window, off after it
    lurch["tcp_true"][late, 0] += 0.2
    assert slip_metrics(lurch, 0.01)["recovery_s"] == pytest.approx(2.5, abs=0.005)
    row = run_metrics(log)
    assert row["rms_arm_joint_error_mrad"] == pytest.approx(1.0)
    assert row["max_x_mm"] == pytest.approx(50.0) and row["rms_y_mm"] == 0.0
    assert slip_metrics({**log, "slip": np.zeros_like(log["slip"])}) == {}
