"""A stop at constant deceleration from a measured state: what every safe state of the controller follows.

Each actuator decelerates from its velocity v0 at its own rate a until it
rests: v(t) = sign(v0) max(|v0| - a t, 0), x(t) = x0 + the integral of v. The
trajectory starts exactly at the measured state, so switching to it commands
no step in position or velocity (bumpless), and it ends at rest where the
motion naturally stops, |v0|^2 / (2 a) beyond x0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.errors import finite_vector


@dataclass(frozen=True)
class StopSample:
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]


class StoppingTrajectory:
    """Constant-deceleration stop of n actuators from (``position``, ``velocity``) at ``deceleration`` (> 0)."""

    def __init__(self, position: NDArray, velocity: NDArray, deceleration: NDArray) -> None:
        self.start = finite_vector("stop start position", position)
        n = self.start.size
        self.initial_velocity = finite_vector("stop start velocity", velocity, n)
        self.deceleration = finite_vector("stop deceleration", deceleration, n)
        if np.any(self.deceleration <= 0):
            raise ValueError(f"stop deceleration must be > 0, got {self.deceleration}")
        self._stop_time = np.abs(self.initial_velocity) / self.deceleration

    @property
    def duration(self) -> float:
        """s until every actuator rests."""
        return float(self._stop_time.max(initial=0.0))

    def duration_of(self, indices: slice) -> float:
        """s until the actuators ``indices`` rest."""
        return float(self._stop_time[indices].max(initial=0.0))

    def sample(self, t: float) -> StopSample:
        """The trajectory ``t`` s after its start (t < 0 reads as 0)."""
        t = max(t, 0.0)
        v0, a = self.initial_velocity, self.deceleration
        direction = np.sign(v0)
        moving = t < self._stop_time
        elapsed = np.minimum(t, self._stop_time)
        velocity = np.where(moving, v0 - direction * a * t, 0.0)
        position = self.start + v0 * elapsed - 0.5 * direction * a * elapsed**2
        acceleration = np.where(moving, -direction * a, 0.0)
        return StopSample(position, velocity, acceleration)
