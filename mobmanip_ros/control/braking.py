"""The brake's stop, period by period: the wheels ramped to rest by their own velocity loop, the arm along the
same constant-deceleration stop under torque (while its state is fresh) or IDLE on its brakes; each group goes
IDLE once it has rested for STOP_SETTLE (docs/safety.md)."""
from __future__ import annotations

import numpy as np

from mobmanip_ros.control.stack import ControlStack
from mobmanip_ros.core.controllers import saturate
from mobmanip_ros.core.stopping import StoppingTrajectory
from mobmanip_ros.hardware.drive_set import ARM, WHEELS, DriveSet

STOP_SETTLE = 0.2
"""s the wheels are held at zero speed after their ramp ends, before they go IDLE."""


class BrakeStop:
    """One stop at a time over ``drives``; ``running`` while it still brings armed drives to rest."""

    def __init__(self, stack: ControlStack, drives: DriveSet, period: float) -> None:
        self.stack, self.drives, self.period = stack, drives, period
        self._stop: StoppingTrajectory | None = None
        self._started = 0.0

    @property
    def running(self) -> bool:
        return self._stop is not None and any(self.drives.armed.values())

    def start(self, now: float, position: np.ndarray, velocity: np.ndarray, arm_controlled: bool) -> None:
        """From the last measured state; the arm IDLE now unless ``arm_controlled``."""
        self._stop = self.stack.stop_from(position, velocity)
        self._started = now
        if not arm_controlled:
            self.drives.disarm("arm")
        if self.drives.armed["wheels"]:
            self.drives.wheels_to_velocity_control()
        self.step(now, (position, velocity) if arm_controlled else None)

    def cancel(self) -> None:
        self._stop = None

    def step(self, now: float, state: tuple | None) -> np.ndarray:
        """One period of the stop (``state``: the measured position and velocity, None when not fresh: the arm
        goes IDLE at once). Returns the arm torques sent (zeros when none)."""
        torque = np.zeros(10)
        if self._stop is None:
            return torque
        t = now - self._started
        if self.drives.armed["arm"]:
            arm_stop = self._stop.duration_of(ARM)
            if state is None or t > arm_stop + (STOP_SETTLE if arm_stop > self.period else 0.0):
                self.drives.disarm("arm")
            else:
                held = self.stack.hold_torque(state[0], state[1], self._stop.sample(t))
                torque[ARM] = saturate(held, self.stack.effort_limits)[0][ARM]
                self.drives.send_torques(torque, ("arm",))
        if self.drives.armed["wheels"]:
            if t > self._stop.duration_of(WHEELS) + STOP_SETTLE:
                self.drives.disarm("wheels")
            else:
                self.drives.send_wheel_velocities(self._stop.sample(t).velocity[WHEELS])
        if not any(self.drives.armed.values()):
            self._stop = None
        return torque
