"""Rate and step limits on the reference the torque law tracks (a safety envelope around the planner).

The planner's reference is smooth by construction (its own velocity and
acceleration limits), but the controller cannot trust a topic: a rogue
publisher, a planner restarted elsewhere, or a resynchronisation can step it.
``ReferenceLimiter`` passes a reference through unchanged while it moves within
the envelope (each increment within the velocity limit and each velocity change
within the acceleration limit over the time since the last one, with a margin
for delivery jitter). When it does not, the limiter leaves pass-through and
moves its own reference towards the incoming one with bounded velocity and
acceleration, on a profile that brakes in time not to overshoot,

    v_target = v_ref + sign(d) min(k |d|, v_brake(|d|)),  d = p_ref - p,

with v_brake the discrete-time form of sqrt(2 a_max |d|) (the speed from which
a_max still stops within |d|, for a velocity held over each step),

clipped to the velocity limit and slewed at the acceleration limit; it rejoins
pass-through once it has caught up. ``reset`` starts it at the measured state,
so arming commands no step. What it holds back (``excess``) is reported.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.errors import finite_vector

JITTER_MARGIN = 1.25
"""An increment may exceed the limits by this factor: two planner steps can land in one control period."""
APPROACH_GAIN = 10.0
"""1/s: the final approach is exponential with a 0.1 s time constant."""
FAR = 1e6
"""rad: a reference farther than this is approached as if it were this far (no overflow for absurd ones)."""
CATCH_UP_TOLERANCE = 1e-4
"""rad: a limited reference this close to the incoming one (and at its velocity) rejoins pass-through."""


@dataclass(frozen=True)
class LimitedReference:
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    excess: float       # rad: the largest distance between the incoming and the limited reference
    limited: bool       # False: the incoming reference passed through unchanged


class ReferenceLimiter:
    """Limits n actuators' reference to ``velocity_limit`` (rad/s) and ``acceleration_limit`` (rad/s^2)."""

    def __init__(self, velocity_limit: NDArray, acceleration_limit: NDArray) -> None:
        self.velocity_limit = finite_vector("velocity_limit", velocity_limit)
        n = self.velocity_limit.size
        self.acceleration_limit = finite_vector("acceleration_limit", acceleration_limit, n)
        if np.any(self.velocity_limit <= 0) or np.any(self.acceleration_limit <= 0):
            raise ValueError("reference limits must be > 0")
        self._position: NDArray[np.float64] | None = None
        self._velocity = np.zeros(n)
        self._incoming = (np.zeros(n), np.zeros(n))
        self._passing = False

    def reset(self, position: NDArray, velocity: NDArray) -> None:
        """Start from the measured state (velocity clipped to the limit); the next reference is checked against it."""
        n = self.velocity_limit.size
        self._position = finite_vector("limiter position", position, n).copy()
        self._velocity = np.clip(finite_vector("limiter velocity", velocity, n), -self.velocity_limit,
                                 self.velocity_limit)
        # The measured state counts as the last reference: one within the envelope of it passes at once.
        self._incoming = (self._position.copy(), self._velocity.copy())
        self._passing = True

    def step(self, position: NDArray, velocity: NDArray, acceleration: NDArray, dt: float) -> LimitedReference:
        """The reference to track ``dt`` s after the previous step, given the newest incoming one."""
        if self._position is None:
            raise RuntimeError("ReferenceLimiter.step before reset")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        v_max, a_max = self.velocity_limit, self.acceleration_limit
        if self._passing:
            # Increments of the incoming reference itself, with room for delivery jitter.
            last_position, last_velocity = self._incoming
            within = (np.all(np.abs(position - last_position) <= JITTER_MARGIN * v_max * dt + CATCH_UP_TOLERANCE)
                      and np.all(np.abs(velocity - last_velocity) <= JITTER_MARGIN * a_max * dt))
        else:
            # Rejoining: only where the limited reference already is.
            within = (np.all(np.abs(position - self._position) <= CATCH_UP_TOLERANCE)
                      and np.all(np.abs(velocity - self._velocity) <= a_max * dt))
        within = within and np.all(np.abs(velocity) <= v_max) and np.all(np.abs(acceleration) <= JITTER_MARGIN * a_max)
        self._incoming = (position, velocity)
        if within:
            self._passing = True
            self._position, self._velocity = position.copy(), velocity.copy()
            return LimitedReference(self._position, self._velocity, acceleration, 0.0, False)
        self._passing = False
        gap = position - self._position
        distance = np.minimum(np.abs(gap), FAR)
        # The fastest approach that can still stop on the target, for a velocity held constant over each step.
        braking = a_max * dt * (np.sqrt(2.0 * distance / (a_max * dt * dt) + 0.25) - 0.5)
        target = velocity + np.sign(gap) * np.minimum(APPROACH_GAIN * distance, braking)
        target = np.clip(target, -v_max, v_max)
        change = np.clip(target - self._velocity, -a_max * dt, a_max * dt)
        self._velocity = self._velocity + change
        self._position = self._position + self._velocity * dt
        excess = float(np.max(np.abs(position - self._position)))
        return LimitedReference(self._position.copy(), self._velocity.copy(), change / dt, excess, True)
