"""Validated robot description loaded from ``config/robot.yaml`` (paper Table 2).

Every key is checked at load: a missing key, a list of the wrong length or a
non-physical value (negative mass, zero wheel radius) raises ``ConfigError``
naming the dotted key, so a bad file never reaches the model.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mobmanip_ros.core.errors import ConfigError, load_yaml_config

ARM_DOF = 6
WHEEL_COUNT = 4


class _Reader:
    """Reads typed values out of a nested mapping, naming the key path in every error."""

    def __init__(self, data: Mapping[str, Any], path: str = "") -> None:
        if not isinstance(data, Mapping):
            raise ConfigError(f"{path or 'robot config'}: expected a mapping, got {type(data).__name__}")
        self._data = data
        self._path = path

    def _key(self, key: str) -> str:
        return f"{self._path}.{key}" if self._path else key

    def _raw(self, key: str) -> Any:
        if key not in self._data:
            raise ConfigError(f"{self._key(key)}: missing key")
        return self._data[key]

    def section(self, key: str) -> _Reader:
        return _Reader(self._raw(key), self._key(key))

    def number(self, key: str, *, positive: bool = False, non_negative: bool = False) -> float:
        value = self._raw(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise ConfigError(f"{self._key(key)}: expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise ConfigError(f"{self._key(key)}: must be > 0, got {value}")
        if non_negative and value < 0:
            raise ConfigError(f"{self._key(key)}: must be >= 0, got {value}")
        return float(value)

    def vector(self, key: str, size: int, *, positive: bool = False, non_negative: bool = False) -> np.ndarray:
        value = self._raw(key)
        if not isinstance(value, (list, tuple)) or len(value) != size:
            raise ConfigError(f"{self._key(key)}: expected a list of {size} numbers, got {value!r}")
        sub = _Reader({str(i): v for i, v in enumerate(value)}, self._key(key))
        return np.array([sub.number(str(i), positive=positive, non_negative=non_negative) for i in range(size)])

    def matrix(self, key: str, rows: int, cols: int) -> np.ndarray:
        value = self._raw(key)
        if not isinstance(value, (list, tuple)) or len(value) != rows:
            raise ConfigError(f"{self._key(key)}: expected {rows} rows of {cols} numbers, got {value!r}")
        sub = _Reader({str(i): v for i, v in enumerate(value)}, self._key(key))
        return np.vstack([sub.vector(str(i), cols) for i in range(rows)])

    def names(self, key: str, size: int) -> tuple[str, ...]:
        value = self._raw(key)
        if (not isinstance(value, (list, tuple)) or len(value) != size
                or not all(isinstance(v, str) and v for v in value) or len(set(value)) != size):
            raise ConfigError(f"{self._key(key)}: expected {size} distinct names, got {value!r}")
        return tuple(value)

    def choices(self, key: str, size: int, allowed: tuple[str, ...]) -> tuple[str, ...]:
        value = self._raw(key)
        if not isinstance(value, (list, tuple)) or len(value) != size or any(v not in allowed for v in value):
            raise ConfigError(f"{self._key(key)}: expected {size} values out of {allowed}, got {value!r}")
        return tuple(value)


@dataclass(frozen=True)
class Placement:
    """A fixed transform: translation (m) and roll-pitch-yaw (rad, extrinsic x-y-z)."""

    xyz: np.ndarray
    rpy: np.ndarray


@dataclass(frozen=True)
class ArmConfig:
    """The 6-DOF arm: standard DH (Table 2), link masses, centres of mass, inertia approximation, limits."""

    joint_names: tuple[str, ...]
    dh_theta_offset: np.ndarray
    dh_a: np.ndarray
    dh_d: np.ndarray
    dh_alpha: np.ndarray
    mass: np.ndarray
    center_of_mass: np.ndarray          # (6, 3), in DH frame i
    cylinder_radius: np.ndarray
    cylinder_length: np.ndarray
    cylinder_axis: tuple[str, ...]
    rotor_inertia: np.ndarray           # kg m^2 at the joint (armature)
    position_limit: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray
    home_posture: np.ndarray            # rad, within position_limit
    mount: Placement
    tcp: Placement


@dataclass(frozen=True)
class PlatformConfig:
    """The four-mecanum-wheel platform (Table 2 footnote, Eq. 1 and 9)."""

    mass: float
    center_of_mass: np.ndarray
    length: float
    width: float
    height: float
    half_wheelbase: float   # L of Eq. 1
    half_track: float       # W of Eq. 1
    wheel_radius: float     # R
    wheel_mass: float
    wheel_width: float
    wheel_names: tuple[str, ...]
    wheel_viscous_friction: np.ndarray
    rolling_resistance_coefficient: float
    wheel_effort_limit: float
    wheel_velocity_limit: float

    @property
    def yaw_inertia(self) -> float:
        """J_z of Eq. 9: uniform box of the platform's length and width about its vertical axis."""
        return self.mass * (self.length**2 + self.width**2) / 12.0

    @property
    def wheel_inertia(self) -> float:
        """J_w of Eq. 9: a solid disc about the axle."""
        return 0.5 * self.wheel_mass * self.wheel_radius**2


@dataclass(frozen=True)
class RobotConfig:
    """The whole robot; actuator order is the four wheels (A-D) then the six arm joints."""

    arm: ArmConfig
    platform: PlatformConfig
    gravity: np.ndarray

    @property
    def actuator_names(self) -> tuple[str, ...]:
        return self.platform.wheel_names + self.arm.joint_names

    @property
    def effort_limits(self) -> np.ndarray:
        """N m per actuator, in ``actuator_names`` order."""
        return np.concatenate([np.full(len(self.platform.wheel_names), self.platform.wheel_effort_limit),
                               self.arm.effort_limit])


def _placement(reader: _Reader) -> Placement:
    return Placement(xyz=reader.vector("xyz", 3), rpy=reader.vector("rpy", 3))


def robot_config_from_dict(data: Mapping[str, Any]) -> RobotConfig:
    """Validate a parsed robot.yaml and build the configuration; raises ``ConfigError``."""
    root = _Reader(data)
    arm = root.section("arm")
    dh = arm.section("dh")
    cyl = arm.section("inertia_cylinder")
    n = ARM_DOF
    arm_cfg = ArmConfig(
        joint_names=arm.names("joint_names", n),
        dh_theta_offset=dh.vector("theta_offset", n),
        dh_a=dh.vector("a", n),
        dh_d=dh.vector("d", n),
        dh_alpha=dh.vector("alpha", n),
        mass=arm.vector("mass", n, positive=True),
        center_of_mass=arm.matrix("center_of_mass", n, 3),
        cylinder_radius=cyl.vector("radius", n, positive=True),
        cylinder_length=cyl.vector("length", n, positive=True),
        cylinder_axis=cyl.choices("axis", n, ("x", "y", "z")),
        rotor_inertia=arm.vector("rotor_inertia", n, non_negative=True),
        position_limit=arm.vector("position_limit", n, positive=True),
        velocity_limit=arm.vector("velocity_limit", n, positive=True),
        effort_limit=arm.vector("effort_limit", n, positive=True),
        home_posture=arm.vector("home_posture", n),
        mount=_placement(arm.section("mount")),
        tcp=_placement(arm.section("tcp")),
    )
    if np.any(np.abs(arm_cfg.home_posture) > arm_cfg.position_limit):
        raise ConfigError(f"arm.home_posture: beyond arm.position_limit: {arm_cfg.home_posture.tolist()}")
    plat = root.section("platform")
    platform_cfg = PlatformConfig(
        mass=plat.number("mass", positive=True),
        center_of_mass=plat.vector("center_of_mass", 3),
        length=plat.number("length", positive=True),
        width=plat.number("width", positive=True),
        height=plat.number("height", positive=True),
        half_wheelbase=plat.number("half_wheelbase", positive=True),
        half_track=plat.number("half_track", positive=True),
        wheel_radius=plat.number("wheel_radius", positive=True),
        wheel_mass=plat.number("wheel_mass", positive=True),
        wheel_width=plat.number("wheel_width", positive=True),
        wheel_names=plat.names("wheel_names", WHEEL_COUNT),
        wheel_viscous_friction=plat.vector("wheel_viscous_friction", WHEEL_COUNT, non_negative=True),
        rolling_resistance_coefficient=plat.number("rolling_resistance_coefficient", non_negative=True),
        wheel_effort_limit=plat.number("wheel_effort_limit", positive=True),
        wheel_velocity_limit=plat.number("wheel_velocity_limit", positive=True),
    )
    names = platform_cfg.wheel_names + arm_cfg.joint_names
    if len(set(names)) != len(names):
        raise ConfigError("platform.wheel_names and arm.joint_names: actuator names must be distinct")
    return RobotConfig(arm=arm_cfg, platform=platform_cfg, gravity=root.vector("gravity", 3))


def load_robot_config(path: str | Path) -> RobotConfig:
    """Read and validate a robot.yaml file."""
    return load_yaml_config(path, "robot config", robot_config_from_dict)
