"""The controller's ten drives on their two buses (ODrive CAN Simple, firmware 0.6): what it sends them, and what
it knows of them from their feedback.

``DriveSet`` turns intentions into frames (arm, disarm, torque batches, the wheels' velocity stop, Clear_Errors,
Estop), decodes the feedback into one ``JointSample`` per bus, and judges the drives: an axis error any
heartbeat carried since the last Clear_Errors (latched here, so the drive's next heartbeat cannot hide it), a
drive that left closed loop while armed, a position that jumped, a control mode another host set. A send that
fails, whatever the exception (a ``CanError`` from the bus, a ``TypeError`` or ``OSError`` from a broken peer
or driver), is counted by type and recorded for the period; it never leaves this class, and the other bus's
frames still go.

Every time is seconds on one clock, the clock the feedback frames are stamped with (wall time on the robot,
simulated time in the scenario tests).
"""
from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence

import numpy as np

from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.hardware.drives import BUS_NAMES, DriveLayout, DriveSpec
from mobmanip_ros.hardware.feedback import FeedbackTracker, JointSample, joint_velocity_limits
from mobmanip_ros.hardware.protocol import (
    AXIS_ERROR_ESTOP_REQUESTED,
    AxisState,
    CanSimpleCodec,
    ControlMode,
    MessageId,
    split_arbitration_id,
)

Frames = list[tuple[int, bytes]]
SendFrames = Callable[[str, Frames], None]
"""Sends (id, data) frames on the named bus, in order; raises whatever the bus raises."""
ARMING_GRACE_HEARTBEATS = 2.5
"""A drive's heartbeat this many heartbeat periods after it was armed must say CLOSED_LOOP_CONTROL."""
CLEAR_ERRORS_SETTLE = 1.5
"""Heartbeat periods after a Clear_Errors in which heartbeats may still carry the cleared errors."""
WHEELS, ARM = slice(0, 4), slice(4, 10)
"""The actuators of each bus in the 10-actuator order."""


class DriveSet:
    """The drives of ``layout`` (actuator order: wheels A-D, then the arm) behind ``send``."""

    def __init__(self, layout: DriveLayout, robot: RobotConfig, channels: dict[str, str], send: SendFrames,
                 feedback_period: float, codec: CanSimpleCodec | None = None) -> None:
        self.layout, self.channels, self._send_bus = layout, channels, send
        self.codec = codec or CanSimpleCodec()
        self.on_bus = {bus: layout.on_bus(bus) for bus in BUS_NAMES}   # once: the cycle uses it every period
        self.trackers = {bus: FeedbackTracker(self.on_bus[bus], self.codec,
                                              joint_velocity_limits(robot, self.on_bus[bus]),
                                              feedback_period=feedback_period) for bus in BUS_NAMES}
        self.samples: dict[str, JointSample | None] = {bus: None for bus in BUS_NAMES}
        self.completed = {bus: 0 for bus in BUS_NAMES}     # samples completed since start
        self.armed = {bus: False for bus in BUS_NAMES}     # closed loop requested
        self._armed_at = {bus: float("inf") for bus in BUS_NAMES}
        self.heartbeat_period = 1.0 / layout.heartbeat_rate
        self.arming_grace = ARMING_GRACE_HEARTBEATS * self.heartbeat_period
        self._estop_cleared_at = float("-inf")
        self._distrusted: dict[str, str] = {}      # joint -> why, until Clear_Errors (jumps, foreign commands)
        self.send_errors: Counter[str] = Counter()         # failed sends by exception type, since start
        self.failed_send = ""                               # this period's failed send, if any
        self.last_send_error = ""

    def where(self, drive: DriveSpec) -> str:
        """``joint (channel:node)``, as faults and diagnostics name a drive."""
        return f"{drive.joint} ({self.channels[drive.bus]}:{drive.node_id})"

    # -- feedback ----------------------------------------------------------------------------------------------
    def ingest(self, bus: str, can_id: int, data: bytes, stamp: float, *, is_extended: bool = False,
               is_remote: bool = False, is_error_frame: bool = False) -> bool:
        """One received frame; True when it completed a sample of ``bus`` (then in ``samples``). A drive whose
        position jumped and was re-baselined cannot be trusted: a fault until the next Clear_Errors."""
        if split_arbitration_id(can_id)[1] == MessageId.SET_CONTROLLER_MODE and not (is_extended or is_remote
                                                                                   or is_error_frame):
            self._foreign_command(bus, can_id)
            return False
        tracker = self.trackers[bus]
        if not tracker.ingest(can_id, data, stamp, is_extended=is_extended, is_remote=is_remote,
                              is_error_frame=is_error_frame):
            return False
        sample = self.samples[bus] = tracker.take_sample()
        self.completed[bus] += 1
        for drive, jumped in zip(self.on_bus[bus], sample.rebaselined, strict=True):
            if jumped:
                self._distrusted[drive.joint] = (f"{self.where(drive)}: position jumped and was re-baselined; its "
                                                 "encoder cannot be trusted")
        return True

    def _foreign_command(self, bus: str, can_id: int) -> None:
        """Another host set a drive's control mode (this one never receives its own frames): the platform guard
        took the wheels, or something else commands these drives. Either way they are not this controller's."""
        node_id = split_arbitration_id(can_id)[0]
        for drive in self.on_bus[bus]:
            if drive.node_id == node_id:
                self._distrusted[drive.joint] = (f"{self.where(drive)}: another host set its control mode (the "
                                                 "platform guard took over, or a second controller is on the bus)")

    def state(self, now: float, max_age: float) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(positions, velocities, per-actuator sample instants) of the 10 actuators if both buses' samples are at
        most ``max_age`` s old (and none is from the future), else None."""
        wheels, arm = self.samples["wheels"], self.samples["arm"]
        if wheels is None or arm is None:
            return None
        if not (now - min(wheels.stamp, arm.stamp) <= max_age and max(wheels.stamp, arm.stamp) - now <= max_age):
            return None
        return (np.concatenate([wheels.position, arm.position]), np.concatenate([wheels.velocity, arm.velocity]),
                np.repeat([wheels.stamp, arm.stamp], (4, 6)))

    def faults(self) -> dict[str, str]:
        """Per joint, why its drive cannot be trusted: an axis error latched since the last Clear_Errors, closed
        loop left while armed (after the arming grace), or a position jump."""
        out = dict(self._distrusted)
        for bus, tracker in self.trackers.items():
            status, latched = tracker.axis_status(), tracker.latched_errors()
            for drive, (joint, state, _error, stamp), error in zip(self.on_bus[bus], status, latched,
                                                                  strict=True):
                reason = ""
                if error:
                    reason = f"{self.where(drive)}: axis error 0x{error:x}"
                elif (self.armed[bus] and stamp > self._armed_at[bus] + self.arming_grace
                      and state != AxisState.CLOSED_LOOP_CONTROL):
                    reason = f"{self.where(drive)}: left closed loop (axis state {state})"
                if reason:
                    out[joint] = f"{out[joint]}, {reason.split(': ', 1)[1]}" if joint in out else reason
        return out

    def estopped(self) -> list[str]:
        """Drives whose latest heartbeat since the last ``clear_estop`` says ESTOP_REQUESTED."""
        return [joint for tracker in self.trackers.values() for joint, _state, error, stamp in tracker.axis_status()
                if error & AXIS_ERROR_ESTOP_REQUESTED and stamp > self._estop_cleared_at]

    def drive_status(self) -> list[tuple[DriveSpec, int, int, float]]:
        """Per drive (spec, axis state, axis error, heartbeat stamp) from its latest heartbeat."""
        return [(drive, state, error, stamp) for bus, tracker in self.trackers.items()
                for drive, (_joint, state, error, stamp) in zip(self.on_bus[bus], tracker.axis_status(),
                                                                strict=True)]

    # -- commands ----------------------------------------------------------------------------------------------
    def _send(self, bus: str, frames: Frames) -> bool:
        """Send on one bus; a failure of any kind is counted and recorded (the caller goes on with the other bus)."""
        if not frames:
            return True
        try:
            self._send_bus(bus, frames)
        except Exception as exc:  # noqa: BLE001 - a broken bus or peer must end in a reported fault, not a dead loop
            self.send_errors[type(exc).__name__] += 1
            self.failed_send = self.last_send_error = f"CAN send on {bus} failed: {type(exc).__name__}: {exc}"
            return False
        return True

    def take_failed_send(self) -> str:
        """This period's failed send ('' if none), and a new period begins."""
        failed, self.failed_send = self.failed_send, ""
        return failed

    def arm(self, bus: str, now: float) -> None:
        """Torque mode, a zero torque setpoint, then closed loop for every drive of ``bus`` (an ODrive keeps its last
        input_torque across IDLE: armed without the zero, it would apply an old command)."""
        frames: Frames = []
        for d in self.on_bus[bus]:
            frames += [self.codec.encode_controller_mode(d.node_id), self.codec.encode_torque(d.node_id, 0.0),
                       self.codec.encode_axis_state(d.node_id, AxisState.CLOSED_LOOP_CONTROL)]
        self._send(bus, frames)
        self.armed[bus], self._armed_at[bus] = True, now

    def disarm(self, bus: str) -> None:
        """Every drive of ``bus`` to IDLE (the arm's brakes hold; the wheels are unpowered)."""
        self._send(bus, [self.codec.encode_axis_state(d.node_id, AxisState.IDLE) for d in self.on_bus[bus]])
        self.armed[bus], self._armed_at[bus] = False, float("inf")

    def send_torques(self, torque: np.ndarray, buses: Sequence[str] = BUS_NAMES) -> None:
        """Joint torques (N m, 10 actuators) as torque commands to the drives of ``buses``."""
        for bus in buses:
            part = torque[WHEELS] if bus == "wheels" else torque[ARM]
            self._send(bus, [self.codec.encode_torque(d.node_id, d.motor_torque(float(tau)))
                             for d, tau in zip(self.on_bus[bus], part, strict=True)])

    def wheels_to_velocity_control(self) -> None:
        """The wheel drives to their own velocity loop (which needs no host feedback), for a stop."""
        self._send("wheels", [self.codec.encode_controller_mode(d.node_id, ControlMode.VELOCITY_CONTROL)
                              for d in self.on_bus["wheels"]])

    def send_wheel_velocities(self, velocity: np.ndarray) -> None:
        """Wheel rates (rad/s, 4) as velocity setpoints."""
        self._send("wheels", [self.codec.encode_velocity(d.node_id, d.motor_turns(float(v)))
                              for d, v in zip(self.on_bus["wheels"], velocity, strict=True)])

    def clear_errors(self, now: float) -> str:
        """Clear_Errors to every drive, and the faults judged here forgotten; the failed send's reason, or ''."""
        failed = [bus for bus in BUS_NAMES if not self._send(bus, [self.codec.encode_clear_errors(d.node_id)
                                                                    for d in self.on_bus[bus]])]
        if failed:
            return self.failed_send
        settled = now + CLEAR_ERRORS_SETTLE * self.heartbeat_period
        for tracker in self.trackers.values():
            tracker.clear_latched_errors(settled)
        self._distrusted = {}
        return ""

    def clear_estop(self, now: float) -> str:
        """``clear_errors``, and the drives' ESTOP_REQUESTED heartbeats forgotten once settled."""
        failed = self.clear_errors(now)
        if not failed:
            self._estop_cleared_at = now + CLEAR_ERRORS_SETTLE * self.heartbeat_period
        return failed

    def estop(self) -> list[str]:
        """ODrive's Estop frame to every drive (each disarms at once, its error latched until Clear_Errors); the
        reasons of the buses whose frames failed (those drives may still run and stay marked armed)."""
        failed = []
        for bus in BUS_NAMES:
            if self._send(bus, [self.codec.encode_estop(d.node_id) for d in self.on_bus[bus]]):
                self.armed[bus], self._armed_at[bus] = False, float("inf")
            else:
                failed.append(self.failed_send)
        return failed
