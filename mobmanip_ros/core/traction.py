"""Wheel traction from an external localisation: how much of the commanded platform motion really happens.

With the same slip ratio S on all four wheels, Eq. 16 gives the body twist (1 - S) J_c theta_dot: the
platform moves at a fraction ``traction`` = 1 - S of what the wheel odometry says. Given the platform's
twist from an external localisation (motion capture, vision) and the wheel odometry's twist, the least-
squares ratio of the two is that fraction. The yaw rate enters scaled by the wheels' lever arm W + L, so
all three components are speeds at the wheels. The estimate is low-pass filtered, held while the
platform barely moves (the ratio is undefined at rest), and kept in [``floor``, 1]. Wheel odometry alone
cannot estimate it: slip is invisible to the encoders.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from mobmanip_ros.core.errors import finite_vector


class TractionEstimator:
    def __init__(self, lever_arm: float, time_constant: float = 0.3, min_speed: float = 0.02,
                 floor: float = 0.1) -> None:
        if not (lever_arm > 0 and time_constant > 0 and min_speed > 0 and 0 < floor < 1):
            raise ValueError(f"need lever_arm, time_constant, min_speed > 0 and 0 < floor < 1, got {lever_arm}, "
                             f"{time_constant}, {min_speed}, {floor}")
        self.lever_arm, self.time_constant, self.min_speed, self.floor = lever_arm, time_constant, min_speed, floor
        self.traction = 1.0
        self._scale = np.array([1.0, 1.0, lever_arm])

    def update(self, measured_twist: ArrayLike, wheel_twist: ArrayLike, dt: float) -> float:
        """Fold in one period's body twists (v_x, v_y, omega): external, and from the wheel odometry."""
        measured = finite_vector("measured twist", measured_twist, 3) * self._scale
        wheels = finite_vector("wheel twist", wheel_twist, 3) * self._scale
        speed2 = float(wheels @ wheels)
        if speed2 >= self.min_speed**2 and dt > 0:
            ratio = min(max(float(measured @ wheels) / speed2, self.floor), 1.0)
            self.traction += (ratio - self.traction) * dt / (self.time_constant + dt)
        return self.traction
