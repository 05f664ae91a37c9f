"""Drive layout (``config/drives.yaml``): which actuator is which node on which bus, and its units.

Drives speak motor turns, turns/s, motor N*m and amperes; the rest of the stack
speaks joint rad, rad/s and N*m. ``DriveSpec`` converts between them, and
implements Eq. 38 (joint torque = K_id * I + B_id).
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

from mobmanip_ros.core.errors import ConfigError, load_yaml_config

BUS_NAMES = ("wheels", "arm")
TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class DriveSpec:
    """One actuator's drive."""

    joint: str
    bus: str
    node_id: int
    gear_ratio: float
    torque_constant: float   # K_id, N*m of joint torque per A
    torque_offset: float     # B_id, N*m

    def joint_position(self, motor_turns: float) -> float:
        return motor_turns * TWO_PI / self.gear_ratio

    def joint_velocity(self, motor_turns_per_s: float) -> float:
        return motor_turns_per_s * TWO_PI / self.gear_ratio

    def motor_turns(self, joint_position: float) -> float:
        return joint_position * self.gear_ratio / TWO_PI

    def motor_torque(self, joint_torque: float) -> float:
        return joint_torque / self.gear_ratio

    def joint_torque(self, motor_torque: float) -> float:
        return motor_torque * self.gear_ratio

    def torque_from_current(self, current: float) -> float:
        """Eq. 38: tau = K_id I + B_id."""
        return self.torque_constant * current + self.torque_offset

    def current_from_torque(self, torque: float) -> float:
        """Inverse of Eq. 38."""
        return (torque - self.torque_offset) / self.torque_constant

    def with_torque_sensing(self, constant_scale: float, offset_error: float) -> DriveSpec:
        """This drive as it really senses torque when its datasheet Eq. 38 is off: K_id scaled, B_id shifted."""
        return replace(self, torque_constant=self.torque_constant * constant_scale,
                       torque_offset=self.torque_offset + offset_error)


@dataclass(frozen=True)
class DriveLayout:
    """All drives, in actuator order, with the bus timing settings."""

    drives: tuple[DriveSpec, ...]
    bitrate: float
    heartbeat_rate: float
    command_timeout: float

    def on_bus(self, bus: str) -> tuple[DriveSpec, ...]:
        return tuple(d for d in self.drives if d.bus == bus)

    def with_torque_calibration(self, joints: tuple[str, ...], constants: Sequence[float],
                                offsets: Sequence[float]) -> DriveLayout:
        """These drives with Eq. 38's K_id and B_id of ``joints`` replaced (a calibration's result)."""
        new = dict(zip(joints, zip(constants, offsets, strict=True), strict=True))
        drives = tuple(replace(d, torque_constant=float(new[d.joint][0]), torque_offset=float(new[d.joint][1]))
                       if d.joint in new else d for d in self.drives)
        return replace(self, drives=drives)

    def to_dict(self) -> dict:
        """The drives.yaml mapping ``drive_layout_from_dict`` reads back."""
        return {"bitrate": self.bitrate, "heartbeat_rate": self.heartbeat_rate, "command_timeout": self.command_timeout,
                "drives": [{"bus": d.bus, "node_id": d.node_id, "gear_ratio": d.gear_ratio,
                            "torque_constant": d.torque_constant, "torque_offset": d.torque_offset}
                           for d in self.drives]}


def _number(entry: dict, key: str, where: str, positive: bool = False) -> float:
    value = entry.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}.{key}: expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise ConfigError(f"{where}.{key}: must be > 0, got {value}")
    return float(value)


def drive_layout_from_dict(data: dict, actuator_names: tuple[str, ...]) -> DriveLayout:
    """Validate drives.yaml against the robot's actuator names; raises ``ConfigError`` naming the key."""
    if not isinstance(data, dict):
        raise ConfigError("drives config: expected a mapping")
    entries = data.get("drives")
    if not isinstance(entries, list) or len(entries) != len(actuator_names):
        raise ConfigError(f"drives: expected {len(actuator_names)} entries (one per actuator), got {entries!r}")
    drives = []
    for i, (entry, joint) in enumerate(zip(entries, actuator_names, strict=True)):
        where = f"drives.{i}"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: expected a mapping")
        bus = entry.get("bus")
        if bus not in BUS_NAMES:
            raise ConfigError(f"{where}.bus: expected one of {BUS_NAMES}, got {bus!r}")
        node_id = entry.get("node_id")
        if isinstance(node_id, bool) or not isinstance(node_id, int) or not 0 <= node_id <= 0x3F:
            raise ConfigError(f"{where}.node_id: expected an integer 0..63, got {node_id!r}")
        drives.append(DriveSpec(joint, bus, node_id, _number(entry, "gear_ratio", where, positive=True),
                                _number(entry, "torque_constant", where, positive=True),
                                _number(entry, "torque_offset", where)))
    for bus in BUS_NAMES:
        ids = [d.node_id for d in drives if d.bus == bus]
        if len(ids) != len(set(ids)):
            raise ConfigError(f"drives: node ids on bus {bus!r} must be unique, got {ids}")
    return DriveLayout(tuple(drives), _number(data, "bitrate", "drives config", positive=True),
                       _number(data, "heartbeat_rate", "drives config", positive=True),
                       _number(data, "command_timeout", "drives config", positive=True))


def load_drive_layout(path: str | Path, actuator_names: tuple[str, ...]) -> DriveLayout:
    """Read and validate drives.yaml against the robot's actuators."""
    return load_yaml_config(path, "drives config", lambda data: drive_layout_from_dict(data, actuator_names))
