"""Identified arm parameters on disk: what the ``identify`` tool writes and the controller's feed-forward loads.

File (YAML)::

    format: mobmanip_ros/identified_arm/1
    joint_names: [six names, the robot's order]
    inertial_parameters: [66 numbers]   # per link: m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz;
                                        # then the 6 rotor inertias
    viscous_friction: [6]               # N m s/rad
    coulomb_friction: [6]               # N m

The 60 numbers reproduce the identified base parameters (Eq. 32) exactly; the
combinations the data cannot see keep their nominal values.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.errors import ConfigError

FORMAT = "mobmanip_ros/identified_arm/1"


def save_identified_arm(path: str | Path, joint_names: tuple[str, ...], inertial_parameters: np.ndarray,
                        viscous_friction: np.ndarray, coulomb_friction: np.ndarray, **extra: object) -> None:
    data = {"format": FORMAT, "joint_names": list(joint_names),
            "inertial_parameters": [float(x) for x in inertial_parameters],
            "viscous_friction": [float(x) for x in viscous_friction],
            "coulomb_friction": [float(x) for x in coulomb_friction], **extra}
    Path(path).write_text(yaml.safe_dump(data, sort_keys=False))


def load_identified_arm(path: str | Path, nominal: ArmDynamics, joint_names: tuple[str, ...]) -> ArmDynamics:
    """The nominal arm with the file's parameters; ``ConfigError`` naming what is wrong."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read identified parameters: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ConfigError(f"{path}: not an identified-arm file (format must be {FORMAT!r})")
    if tuple(data.get("joint_names", ())) != tuple(joint_names):
        raise ConfigError(f"{path}: joint_names {data.get('joint_names')} do not match the robot's {list(joint_names)}")
    try:
        return nominal.with_parameters(data["inertial_parameters"], data["viscous_friction"], data["coulomb_friction"])
    except KeyError as exc:
        raise ConfigError(f"{path}: missing key {exc.args[0]}") from exc
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"{path}: {exc}") from exc
