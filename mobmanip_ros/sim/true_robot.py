"""The fake hardware's true robot, the one copy: config/fake_hardware.yaml's payload, joint friction and drive
Eq. 38 errors, which the nominal model lacks or has wrong on purpose.

The fake node's parameter defaults, the offline loop's plant and the identification's references all read
it here, so the one-process composition (which loads config/sim.yaml, not the nodes' own files) runs the
same true robot as the separate processes.
"""
from __future__ import annotations

import functools
from typing import Any

from mobmanip_ros.core.errors import ConfigError, load_yaml_config
from mobmanip_ros.resources import config_file

TRUTH_KEYS = ("payload_mass", "payload_com", "calibration_mass", "calibration_com", "arm_viscous_friction",
              "arm_coulomb_friction", "torque_constant_scale", "torque_offset_error")


def _truth(data: Any) -> dict[str, Any]:
    try:
        parameters = data["/**/fake_hardware"]["ros__parameters"]
        return {key: parameters[key] for key in TRUTH_KEYS}
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"/**/fake_hardware ros__parameters must give {', '.join(TRUTH_KEYS)}: missing {exc}") \
            from exc


@functools.cache
def true_robot() -> dict[str, Any]:
    """``TRUTH_KEYS`` -> value (floats, lists of floats) from config/fake_hardware.yaml."""
    return _truth(load_yaml_config(config_file("fake_hardware.yaml"), "fake hardware config", lambda data: data))
