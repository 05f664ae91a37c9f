"""The fake robot's drives without ROS: what the ten emulated ODrives (``hardware.drive_emulator``) apply to the
simulated plant, and the feedback frames they answer with.

``applied_torques``, ``velocity_loops`` and ``feedback_frames`` are what the fake_hardware node runs each drive
period. ``FakeDrives`` runs them on a clock of its own (simulated time), so the controller's ``DriveSet`` and
``Supervisor`` can be driven against the same drives and plant with no ROS graph and no sleeps: the scenario
tests, in simulated time.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mobmanip_ros.hardware.drive_emulator import AxisEmulator, DriveBusEmulator
from mobmanip_ros.hardware.drives import BUS_NAMES, DriveLayout, DriveSpec
from mobmanip_ros.hardware.protocol import CanSimpleCodec, ControlMode
from mobmanip_ros.sim.plant import MobileManipulatorPlant

Frame = tuple[str, int, bytes]
"""(bus, id, data)."""


def actuator_velocity(plant: MobileManipulatorPlant) -> np.ndarray:
    """Wheel rates then arm joint rates (rad/s)."""
    s = plant.state
    return np.concatenate([s.wheel_rate, s.q_dot])


def applied_torques(axes: Sequence[AxisEmulator], plant: MobileManipulatorPlant, limits: np.ndarray) -> np.ndarray:
    """Joint torques (N m) the powered axes apply now, within the actuators' limits."""
    tau = np.array([a.joint_torque(v) for a, v in zip(axes, actuator_velocity(plant), strict=True)])
    return np.clip(tau, -limits, limits)


def velocity_loops(axes: Sequence[AxisEmulator], plant: MobileManipulatorPlant, limits: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(gain, target) of the axes whose velocity loop the plant integrates implicitly (a real drive closes it at
    kHz, far inside one plant step, where an explicit loop on a wheel's spin inertia would oscillate). An axis
    whose loop would exceed its effort limit applies its clipped torque instead."""
    gain, target = np.zeros(len(axes)), np.zeros(len(axes))
    velocity = actuator_velocity(plant)
    for i, axis in enumerate(axes):
        if (axis.powered and axis.control_mode == ControlMode.VELOCITY_CONTROL
                and abs(axis.joint_torque(float(velocity[i]))) < limits[i]):
            gain[i], target[i] = axis.velocity_gain, axis.drive.joint_velocity(axis.velocity_setpoint)
    return gain, target


def step_plant(axes: Sequence[AxisEmulator], plant: MobileManipulatorPlant, limits: np.ndarray, dt: float,
               slip: np.ndarray) -> np.ndarray:
    """Advance the plant ``dt`` s under what the axes apply (idle arm joints held by their brakes); returns the
    torques applied."""
    braked = np.array([not a.powered for a in axes[4:]])
    tau = applied_torques(axes, plant, limits)
    loop = velocity_loops(axes, plant, limits)
    plant.step(np.where(loop[0] > 0, 0.0, tau), dt, slip, braked, loop)
    return tau


def feedback_frames(codec: CanSimpleCodec, drives: Sequence[DriveSpec], sensing: Sequence[DriveSpec],
                    axes: Sequence[AxisEmulator], position: np.ndarray, velocity: np.ndarray, torque: np.ndarray,
                    heartbeat: bool, current_noise: np.ndarray | None = None) -> list[tuple[DriveSpec, int, bytes]]:
    """One period's feedback: every drive's encoder estimate (the arm's first: they complete the controller's
    sample), its Iq (current from ``torque`` by the drives' true Eq. 38, ``sensing``) and, when ``heartbeat``,
    its heartbeat."""
    encoders, others = [], []
    for i, (drive, axis) in enumerate(zip(drives, axes, strict=True)):
        current = sensing[i].current_from_torque(torque[i]) if axis.powered else 0.0
        measured = current + (0.0 if current_noise is None else float(current_noise[i]))
        encoders.append((drive, *codec.encode_encoder_estimate(drive.node_id, drive.motor_turns(position[i]),
                                                               drive.motor_turns(velocity[i]))))
        others.append((drive, *codec.encode_iq(drive.node_id, current, measured)))
        if heartbeat:
            others.append((drive, *codec.encode_heartbeat(drive.node_id, axis.error, axis.state,
                                                          axis.procedure_result)))
    encoders.sort(key=lambda item: item[0].bus != "arm")
    return encoders + others


class FakeDrives:
    """The ten emulated drives and the plant on a simulated clock (s): commands are taken at ``now`` (``send``),
    ``advance`` integrates and enforces the drives' watchdog, ``feedback`` gives the period's frames."""

    def __init__(self, layout: DriveLayout, plant: MobileManipulatorPlant, limits: np.ndarray,
                 velocity_gain: float = 1.5, codec: CanSimpleCodec | None = None) -> None:
        self.codec = codec or CanSimpleCodec()
        self.layout, self.plant, self.limits = layout, plant, limits
        self.emulators = {bus: DriveBusEmulator(layout.on_bus(bus), self.codec, layout.command_timeout, velocity_gain)
                          for bus in BUS_NAMES}
        self.axes = [a for bus in BUS_NAMES for a in self.emulators[bus].axes]
        self.now = 0.0
        self._next_heartbeat = 0.0
        self.encoder_offsets = np.zeros(10)      # fault injection: rad added to what each encoder reports

    def send(self, bus: str, frames: list[tuple[int, bytes]]) -> None:
        """The host's frames on ``bus``, taken by the drives now."""
        for can_id, data in frames:
            self.emulators[bus].handle(can_id, data, self.now)

    def advance(self, until: float, slip: np.ndarray | None = None) -> np.ndarray:
        """The plant to ``until`` under what the axes apply, then the watchdog; returns the torques applied."""
        tau = step_plant(self.axes, self.plant, self.limits, until - self.now, np.zeros(4) if slip is None else slip)
        self.now = until
        for emulator in self.emulators.values():
            emulator.enforce_watchdog(self.now)
        return tau

    def feedback(self, torque: np.ndarray) -> list[Frame]:
        """This period's frames (a heartbeat at the layout's heartbeat rate)."""
        s = self.plant.state
        heartbeat = self.now >= self._next_heartbeat - 1e-9
        if heartbeat:
            self._next_heartbeat = self.now + 1.0 / self.layout.heartbeat_rate
        position = np.concatenate([s.wheel_angle, s.q]) + self.encoder_offsets
        drives = self.layout.drives
        return [(d.bus, can_id, data) for d, can_id, data in feedback_frames(
            self.codec, drives, drives, self.axes, position, actuator_velocity(self.plant), torque, heartbeat)]

    def armed(self) -> list[bool]:
        """Per axis, whether it is powered."""
        return [a.powered for a in self.axes]
