"""The fake hardware's true robot, the one copy: config/fake_hardware.yaml's payload, joint friction and drive
Eq. 38 errors, which the nominal model lacks or has wrong on purpose.

The fake node's parameter defaults, the offline loop's plant and the identification's references all read
it here, so the one-process composition (which loads config/sim.yaml, not the nodes' own files) runs the
same true robot as the separate processes.
"""
from __future__ import annotations

import functools
import math
from typing import Any

from mobmanip_ros.core.errors import ConfigError, load_yaml_config
from mobmanip_ros.resources import config_file

SCALARS = ("payload_mass", "calibration_mass")
VECTORS = ("payload_com", "calibration_com", "arm_viscous_friction", "arm_coulomb_friction", "torque_constant_scale",
           "torque_offset_error")
TRUTH_KEYS = SCALARS + VECTORS


def _finite(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{key}: expected finite numbers, got {value!r}")
    return float(value)


def _truth(data: Any) -> dict[str, float | tuple[float, ...]]:
    """``TRUTH_KEYS`` -> float (a parameter's type follows its default's: an integer in the file stays a float
    here) or tuple of floats, from the parsed file; ``ConfigError`` naming what is missing or wrong."""
    try:
        parameters = data["/**/fake_hardware"]["ros__parameters"]
        truth: dict[str, float | tuple[float, ...]] = {key: _finite(key, parameters[key]) for key in SCALARS}
        for key in VECTORS:
            if not isinstance(parameters[key], list):
                raise ConfigError(f"{key}: expected a list of numbers, got {parameters[key]!r}")
            truth[key] = tuple(_finite(key, x) for x in parameters[key])
        return truth
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"/**/fake_hardware ros__parameters must give {', '.join(TRUTH_KEYS)}: missing {exc}") \
            from exc


@functools.cache
def true_robot() -> dict[str, float | tuple[float, ...]]:
    """``TRUTH_KEYS`` -> value from config/fake_hardware.yaml (immutable values; read once)."""
    return load_yaml_config(config_file("fake_hardware.yaml"), "fake hardware config", _truth)
