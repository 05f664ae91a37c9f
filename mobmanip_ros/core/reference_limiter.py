"""Rate and step limits on the reference the torque law tracks (a safety envelope around the planner).

The planner's reference is smooth by construction (its own velocity and
acceleration limits), but the controller cannot trust a topic: a rogue
publisher, a planner restarted elsewhere, or a resynchronisation can step it.
``ReferenceLimiter`` passes a reference through unchanged while it moves within
the envelope (each increment within the velocity limit and each velocity change
within the acceleration limit over the time since the last one, with a margin
for delivery jitter, and its positions moving as its velocity says). When it
does not, the limiter leaves pass-through and moves its own reference towards
the incoming one with bounded velocity and acceleration, on a profile that
brakes in time not to overshoot,

    v_target = v_ff + sign(d) min(k |d|, v_brake(|d|)),  d = p_ref - p,

with v_ff the reference's velocity where its positions bear it out, else the
rate of its positions (a velocity that disagrees with them is not followed), and
v_brake the discrete-time form of sqrt(2 a_max |d|) (the speed from which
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
"""rad (rad/s, rad/s^2): an incoming reference beyond this is taken as this (no overflow for absurd ones)."""
DRIFT_TIME = 0.2
"""s: the memory of the check that a reference's velocity matches its positions."""
DRIFT_TOLERANCE = 0.05
"""rad: how far (plus two periods at the velocity limit) positions may lag or lead their velocity."""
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
    """Limits n actuators' reference to ``velocity_limit`` (rad/s) and ``acceleration_limit`` (rad/s^2); ``period``
    (s) is the nominal time between steps, the least time an increment is judged over (two references can
    arrive within one period)."""

    def __init__(self, velocity_limit: NDArray, acceleration_limit: NDArray, period: float) -> None:
        self.velocity_limit = finite_vector("velocity_limit", velocity_limit)
        n = self.velocity_limit.size
        self.acceleration_limit = finite_vector("acceleration_limit", acceleration_limit, n)
        if np.any(self.velocity_limit <= 0) or np.any(self.acceleration_limit <= 0) or not period > 0:
            raise ValueError("reference limits and period must be > 0")
        self.period = period
        self._position: NDArray[np.float64] | None = None
        self._velocity = np.zeros(n)
        self._incoming = (np.zeros(n), np.zeros(n))
        self._drift = np.zeros(n)
        self._passing = False

    def reset(self, position: NDArray, velocity: NDArray) -> None:
        """Start from the measured state (velocity clipped to the limit); the next reference is checked against it."""
        n = self.velocity_limit.size
        self._position = finite_vector("limiter position", position, n).copy()
        self._velocity = np.clip(finite_vector("limiter velocity", velocity, n), -self.velocity_limit,
                                 self.velocity_limit)
        # The measured state counts as the last reference: one within the envelope of it passes at once.
        self._incoming = (self._position.copy(), self._velocity.copy())
        self._drift = np.zeros(n)
        self._passing = True

    def step(self, position: NDArray, velocity: NDArray, acceleration: NDArray, dt: float) -> LimitedReference:
        """The reference to track ``dt`` s after the previous step, given the newest incoming one."""
        if self._position is None:
            raise RuntimeError("ReferenceLimiter.step before reset")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        v_max, a_max = self.velocity_limit, self.acceleration_limit
        # An absurd (finite) reference is judged as one FAR away: no sum below can overflow and poison the checks.
        position, velocity = np.clip(position, -FAR, FAR), np.clip(velocity, -FAR, FAR)
        acceleration = np.clip(acceleration, -FAR, FAR)
        last_position, last_velocity = self._incoming
        increment = position - last_position
        self._incoming = (position, velocity)
        # Does the reference move the way its velocity says? The leaky sum of the difference stays within a few
        # periods' motion for a consistent one, whatever the delivery jitter; a claimed velocity the positions do
        # not follow grows it to v * DRIFT_TIME.
        self._drift = self._drift * max(0.0, 1.0 - dt / DRIFT_TIME) + 0.5 * (velocity + last_velocity) * dt - increment
        span = max(dt, self.period)
        consistent = np.abs(self._drift) <= DRIFT_TOLERANCE + 2.0 * v_max * span
        predicted = self._position + self._velocity * dt
        if self._passing:
            # Increments of the incoming reference itself, with room for delivery jitter.
            within = (np.all(np.abs(increment) <= JITTER_MARGIN * v_max * span + CATCH_UP_TOLERANCE)
                      and np.all(np.abs(velocity - last_velocity) <= JITTER_MARGIN * a_max * span))
        else:
            # Rejoining: only where the limited reference already is, at its velocity.
            within = (np.all(np.abs(position - predicted) <= CATCH_UP_TOLERANCE + a_max * dt * dt)
                      and np.all(np.abs(velocity - self._velocity) <= a_max * dt))
        within = (within and consistent.all() and np.all(np.abs(velocity) <= v_max)
                  and np.all(np.abs(acceleration) <= JITTER_MARGIN * a_max))
        if within:
            self._passing = True
            self._position, self._velocity = position.copy(), velocity.copy()
            return LimitedReference(self._position, self._velocity, acceleration, 0.0, False)
        self._passing = False
        # Follow the reference's own motion: its velocity where the positions bear it out, else their increments.
        feed_forward = np.where(consistent, velocity, np.clip(increment / dt, -v_max, v_max))
        gap = position - predicted
        distance = np.minimum(np.abs(gap), FAR)
        # The fastest approach that can still stop on the target, for a velocity held constant over each step.
        braking = a_max * dt * (np.sqrt(2.0 * distance / (a_max * dt * dt) + 0.25) - 0.5)
        target = np.clip(feed_forward + np.sign(gap) * np.minimum(APPROACH_GAIN * distance, braking), -v_max, v_max)
        change = np.clip(target - self._velocity, -a_max * dt, a_max * dt)
        self._velocity = self._velocity + change
        self._position = predicted + change * dt
        excess = float(np.max(np.abs(position - self._position)))
        return LimitedReference(self._position.copy(), self._velocity.copy(), change / dt, excess, True)
