"""Drive side of CAN Simple, for the fake hardware: each axis's state machine and watchdog.

An axis applies its last torque command only while in CLOSED_LOOP_CONTROL and
torque mode, and only while commands keep coming: when none arrives within the
watchdog timeout it raises WATCHDOG_TIMER_EXPIRED and drops to IDLE, as an
ODrive does. In IDLE a wheel is unpowered (zero torque) and an arm joint holds
on its brake.
"""
from __future__ import annotations

from dataclasses import dataclass

from mobmanip_ros.hardware.drives import DriveSpec
from mobmanip_ros.hardware.protocol import (
    AXIS_ERROR_WATCHDOG_TIMER_EXPIRED,
    AxisState,
    AxisStateRequest,
    CanSimpleCodec,
    ControllerModeRequest,
    ControlMode,
    Rejected,
    TorqueCommand,
)


@dataclass
class AxisEmulator:
    drive: DriveSpec
    state: int = AxisState.IDLE
    error: int = 0
    torque_mode: bool = False
    motor_torque: float = 0.0
    last_command: float = float("-inf")

    @property
    def powered(self) -> bool:
        return self.state == AxisState.CLOSED_LOOP_CONTROL and self.torque_mode

    def joint_torque(self) -> float:
        """Torque applied to the joint now (0 unless powered)."""
        return self.drive.joint_torque(self.motor_torque) if self.powered else 0.0


class DriveBusEmulator:
    """All axes of one bus: consumes host frames, enforces the watchdog."""

    def __init__(self, drives: tuple[DriveSpec, ...], codec: CanSimpleCodec, watchdog_timeout: float) -> None:
        self.axes = [AxisEmulator(d) for d in drives]
        self._index = {d.node_id: i for i, d in enumerate(drives)}
        self._codec = codec
        self.watchdog_timeout = watchdog_timeout
        self.rejected = 0

    def handle(self, can_id: int, data: bytes, now: float, *, is_extended: bool = False,
               is_remote: bool = False) -> None:
        decoded = self._codec.decode(can_id, data, is_extended=is_extended, is_remote=is_remote)
        if isinstance(decoded, Rejected):
            self.rejected += 1
            return
        i = self._index.get(decoded.node_id)
        if i is None:
            return
        axis = self.axes[i]
        if isinstance(decoded, TorqueCommand):
            axis.motor_torque = decoded.torque
            axis.last_command = now
        elif isinstance(decoded, AxisStateRequest):
            if decoded.state == AxisState.CLOSED_LOOP_CONTROL:
                axis.error = 0
                axis.last_command = now
                axis.state = AxisState.CLOSED_LOOP_CONTROL
            elif decoded.state == AxisState.IDLE:
                axis.state = AxisState.IDLE
                axis.motor_torque = 0.0
        elif isinstance(decoded, ControllerModeRequest):
            axis.torque_mode = decoded.control_mode == ControlMode.TORQUE_CONTROL

    def enforce_watchdog(self, now: float) -> None:
        for axis in self.axes:
            if axis.state == AxisState.CLOSED_LOOP_CONTROL and now - axis.last_command > self.watchdog_timeout:
                axis.state = AxisState.IDLE
                axis.error |= AXIS_ERROR_WATCHDOG_TIMER_EXPIRED
                axis.motor_torque = 0.0
