"""Declare a node's parameters once, from a table, with descriptions and ranges.

Each node lists ``ParameterSpec`` rows; ``declare`` registers them with
descriptors (type, description, range) and returns the values as a plain
dict. Defaults live in ``config/<node>.yaml``; the table's defaults only make
a node start without a params file.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.node import Node
from rclpy.parameter import Parameter

from mobmanip_ros.resources import config_file

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    length: int | None = None        # required length of an array parameter
    array_of: type | None = None     # element type of an array parameter (for an empty default)

    def descriptor(self) -> ParameterDescriptor:
        if isinstance(self.default, (list, tuple)):
            element = self.array_of or type(self.default[0])
            kind = {float: ParameterType.PARAMETER_DOUBLE_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                    str: ParameterType.PARAMETER_STRING_ARRAY, bool: ParameterType.PARAMETER_BOOL_ARRAY}[element]
        else:
            kind = _TYPES[type(self.default)]
        text = self.description + (f" ({self.length} values)" if self.length else "")
        d = ParameterDescriptor(name=self.name, type=kind, description=text, read_only=True)
        if self.low is not None and kind == ParameterType.PARAMETER_DOUBLE:
            d.floating_point_range = [FloatingPointRange(from_value=float(self.low), to_value=float(self.high))]
        elif self.low is not None and kind == ParameterType.PARAMETER_INTEGER:
            d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
        return d


def declare(node: Node, specs: list[ParameterSpec]) -> dict[str, Any]:
    """Declare every spec on ``node``; returns name -> value. Raises ValueError naming a bad parameter."""
    values: dict[str, Any] = {}
    for spec in specs:
        descriptor = spec.descriptor()
        if isinstance(spec.default, (list, tuple)) and not spec.default:
            # An empty list would be typed BYTE_ARRAY; declare by type and read "unset" as empty.
            value = node.declare_parameter(spec.name, Parameter.Type(descriptor.type), descriptor).value
            value = [] if value is None else value
        else:
            default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
            value = node.declare_parameter(spec.name, default, descriptor).value
        if isinstance(spec.default, (list, tuple)):
            value = list(value)
            if spec.length is not None and len(value) != spec.length:
                raise ValueError(f"{node.get_name()}: parameter {spec.name} needs {spec.length} values, "
                                 f"got {len(value)}")
            if spec.low is not None and any(not spec.low <= v <= spec.high for v in value):
                raise ValueError(f"{node.get_name()}: parameter {spec.name} values must lie in "
                                 f"[{spec.low}, {spec.high}], got {value}")
        values[spec.name] = value
    return values


def config_path(value: str, default_name: str) -> str:
    """A config-file parameter: the given path, or the package's ``config/<default_name>`` when empty."""
    return value or str(config_file(default_name))


CAN_SPECS = [
    ParameterSpec("robot_config", "", "robot description YAML; empty: the package's config/robot.yaml"),
    ParameterSpec("drives_config", "", "drive layout YAML; empty: the package's config/drives.yaml"),
    ParameterSpec("can_interface", "socketcan", "python-can interface: socketcan on the robot, virtual in sim"),
    ParameterSpec("wheel_bus_channel", "can0", "CAN channel of the wheel drives"),
    ParameterSpec("arm_bus_channel", "can1", "CAN channel of the arm drives"),
    ParameterSpec("control_rate", 250.0, "control and feedback rate (Hz), for the bus-load check", 1.0, 2000.0),
]
"""Parameters every node on the CAN bus declares (same names everywhere, so one params file sets them)."""
