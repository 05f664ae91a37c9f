"""Drive side of CAN Simple, for the fake hardware: each axis's state machine, watchdog and error latch.

An axis applies torque only in CLOSED_LOOP_CONTROL: in torque mode its last
torque command, in velocity mode its own velocity loop towards the last
velocity command (the drive's encoder, not the host's feedback, closes it:
this is how the host stops the wheels when its feedback cannot be trusted).
Commands must keep coming: when none arrives within the watchdog timeout the
axis raises WATCHDOG_TIMER_EXPIRED and drops to IDLE, as an ODrive does. An
error latches: the axis refuses CLOSED_LOOP_CONTROL until the host sends
Clear_Errors. In IDLE a wheel is unpowered (zero torque) and an arm joint holds
on its brake.
"""
from __future__ import annotations

from dataclasses import dataclass

from mobmanip_ros.hardware.drives import DriveSpec
from mobmanip_ros.hardware.protocol import (
    AXIS_ERROR_ESTOP_REQUESTED,
    AXIS_ERROR_WATCHDOG_TIMER_EXPIRED,
    AxisState,
    AxisStateRequest,
    CanSimpleCodec,
    ClearErrorsRequest,
    ControllerModeRequest,
    ControlMode,
    EstopRequest,
    Rejected,
    TorqueCommand,
    VelocityCommand,
)


@dataclass
class AxisEmulator:
    drive: DriveSpec
    velocity_gain: float            # N*m per rad/s at the joint, the drive's own velocity loop
    state: int = AxisState.IDLE
    error: int = 0
    control_mode: int = 0           # 0: not configured
    motor_torque: float = 0.0
    velocity_setpoint: float = 0.0  # motor turns/s
    torque_feedforward: float = 0.0  # motor N*m
    last_command: float = float("-inf")

    @property
    def powered(self) -> bool:
        return self.state == AxisState.CLOSED_LOOP_CONTROL and self.control_mode in (
            ControlMode.TORQUE_CONTROL, ControlMode.VELOCITY_CONTROL)

    def joint_torque(self, joint_velocity: float) -> float:
        """Torque applied to the joint now (0 unless powered); ``joint_velocity`` feeds the velocity loop."""
        if not self.powered:
            return 0.0
        if self.control_mode == ControlMode.VELOCITY_CONTROL:
            error = self.drive.joint_velocity(self.velocity_setpoint) - joint_velocity
            return self.velocity_gain * error + self.drive.joint_torque(self.torque_feedforward)
        return self.drive.joint_torque(self.motor_torque)

    def disarm(self, error: int = 0) -> None:
        self.state = AxisState.IDLE
        self.error |= error
        self.motor_torque = self.velocity_setpoint = self.torque_feedforward = 0.0


class DriveBusEmulator:
    """All axes of one bus: consumes host frames, enforces the watchdog."""

    def __init__(self, drives: tuple[DriveSpec, ...], codec: CanSimpleCodec, watchdog_timeout: float,
                 velocity_gain: float) -> None:
        self.axes = [AxisEmulator(d, velocity_gain) for d in drives]
        self._index = {d.node_id: i for i, d in enumerate(drives)}
        self._codec = codec
        self.watchdog_timeout = watchdog_timeout
        self.rejected = 0
        self.refused_arming = 0   # closed-loop requests refused because an error was latched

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
        elif isinstance(decoded, VelocityCommand):
            axis.velocity_setpoint, axis.torque_feedforward = decoded.velocity, decoded.torque_feedforward
            axis.last_command = now
        elif isinstance(decoded, ClearErrorsRequest):
            axis.error = 0
        elif isinstance(decoded, EstopRequest):
            axis.disarm(AXIS_ERROR_ESTOP_REQUESTED)
        elif isinstance(decoded, AxisStateRequest):
            if decoded.state == AxisState.CLOSED_LOOP_CONTROL:
                if axis.error:
                    self.refused_arming += 1
                elif axis.state != AxisState.CLOSED_LOOP_CONTROL:
                    axis.last_command = now
                    axis.state = AxisState.CLOSED_LOOP_CONTROL
            elif decoded.state == AxisState.IDLE:
                axis.disarm()
        elif isinstance(decoded, ControllerModeRequest):
            if decoded.control_mode != axis.control_mode:
                # A mode change starts from rest: no stale setpoint of the other mode applies.
                axis.motor_torque = axis.velocity_setpoint = axis.torque_feedforward = 0.0
            axis.control_mode = decoded.control_mode

    def enforce_watchdog(self, now: float) -> None:
        for axis in self.axes:
            if axis.state == AxisState.CLOSED_LOOP_CONTROL and now - axis.last_command > self.watchdog_timeout:
                axis.disarm(AXIS_ERROR_WATCHDOG_TIMER_EXPIRED)
