"""Declare a node's parameters once, from a table, with descriptions and ranges.

Parameters are read-only unless their row says ``tunable``; a node that has tunable ones registers
``on_tunable_change``, which checks each requested value against its row (type, range, length, finite) and
then hands the whole change to the node, which may refuse it with a reason (``ValueError``); the reply to
``ros2 param set`` carries that reason, and it is logged.

Each node lists ``ParameterSpec`` rows; ``declare`` registers them with
descriptors (type, description, range) and returns the values as a plain
dict. Defaults live in ``config/<node>.yaml``; the table's defaults only make
a node start without a params file. Every rejected value (wrong type, out of
range, NaN or infinity, wrong length) is a ``ConfigError`` naming the node,
the parameter, the value and what is allowed.
"""
from __future__ import annotations

import math
from array import array
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.rclpy_internals import parameter_overrides

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_TYPE_NAMES = {bool: "boolean", int: "integer", float: "finite float", str: "string"}
_REJECTED = (InvalidParameterTypeException, InvalidParameterValueException, ParameterUninitializedException)
"""What rclpy raises when a declared value does not fit its descriptor."""


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    length: int | None = None        # required length of an array parameter
    empty_allowed: bool = False      # an empty array too (its description says what it then means)
    array_of: type | None = None     # element type of an array parameter (for an empty default)
    tunable: bool = False            # may change at run time (``on_tunable_change``); else read-only

    @property
    def is_list(self) -> bool:
        return isinstance(self.default, (list, tuple))

    @property
    def element_type(self) -> type:
        """The type of the value, or of each element of an array parameter."""
        return (self.array_of or type(self.default[0])) if self.is_list else type(self.default)

    def descriptor(self) -> ParameterDescriptor:
        if self.is_list:
            kind = {float: ParameterType.PARAMETER_DOUBLE_ARRAY, int: ParameterType.PARAMETER_INTEGER_ARRAY,
                    str: ParameterType.PARAMETER_STRING_ARRAY,
                    bool: ParameterType.PARAMETER_BOOL_ARRAY}[self.element_type]
        else:
            kind = _TYPES[type(self.default)]
        text = self.description + (f" ({self.length} values)" if self.length else "")
        d = ParameterDescriptor(name=self.name, type=kind, description=text, read_only=not self.tunable)
        if self.low is not None and kind == ParameterType.PARAMETER_DOUBLE:
            d.floating_point_range = [FloatingPointRange(from_value=float(self.low), to_value=float(self.high))]
        elif self.low is not None and kind == ParameterType.PARAMETER_INTEGER:
            d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=1)]
        return d

    def allowed(self) -> str:
        """What the parameter accepts, in words: 'a list of 3 finite floats, each in [0.0, 1.0]'."""
        kind = _TYPE_NAMES[self.element_type]
        if self.is_list:
            text = f"a list of {self.length if self.length is not None else 'any number of'} {kind}s"
            text += " (or an empty one)" if self.empty_allowed else ""
        else:
            text = f"{'an' if kind[0] in 'aeiou' else 'a'} {kind}"
        if self.low is not None:
            text += f"{', each' if self.is_list else ''} in [{self.low}, {self.high}]"
        return text

    def accepts(self, value: Any) -> bool:
        """Whether a value of the declared type is finite, in range and of the required length."""
        items = list(value) if self.is_list else [value]
        if self.is_list and self.length is not None and len(items) != self.length \
                and not (self.empty_allowed and not items):
            return False
        if any(isinstance(v, float) and not math.isfinite(v) for v in items):
            return False
        return self.low is None or all(self.low <= v <= self.high for v in items)

    def rejection(self, node: str, value: Any) -> ConfigError:
        """The error for ``value``: node, parameter, value and what is allowed."""
        items = value if isinstance(value, list) else [value]
        hint = ""
        if self.element_type is float and any(type(v) is int for v in items):
            hint = " (write floats with a decimal point: 8.0, not 8)"
        return ConfigError(f"{node}: parameter {self.name} = {value!r} is not allowed: "
                           f"expected {self.allowed()}{hint}")


def _requested_value(node: Node, spec: ParameterSpec) -> Any:
    """The value rclpy refused: the override (command line, params file) if any, else the table default.

    rclpy's exceptions carry it only inside their text, so this reads rclpy's own override table."""
    override = parameter_overrides(node).get(spec.name)
    value = spec.default if override is None else override.value
    return list(value) if isinstance(value, (tuple, array)) else value


def declare(node: Node, specs: list[ParameterSpec]) -> dict[str, Any]:
    """Declare every spec on ``node``; returns name -> value. Raises ConfigError naming a refused value."""
    values: dict[str, Any] = {}
    for spec in specs:
        descriptor = spec.descriptor()
        try:
            if spec.is_list and not spec.default:
                # An empty list would be typed BYTE_ARRAY; declare by type and read "unset" as empty.
                value = node.declare_parameter(spec.name, Parameter.Type(descriptor.type), descriptor).value
                value = [] if value is None else value
            else:
                default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
                value = node.declare_parameter(spec.name, default, descriptor).value
        except _REJECTED as exc:
            raise spec.rejection(node.get_name(), _requested_value(node, spec)) from exc
        if spec.is_list:
            value = list(value)
        if not spec.accepts(value):
            raise spec.rejection(node.get_name(), value)
        values[spec.name] = value
    return values


def flattened(section: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """A params file's ``ros__parameters`` map with its nested groups as the node sees them: ``{"smc": {"kp":
    1.0}}`` -> ``{"smc.kp": 1.0}``."""
    out: dict[str, Any] = {}
    for key, value in section.items():
        if isinstance(value, dict):
            out.update(flattened(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def nested(parameters: dict[str, Any]) -> dict[str, Any]:
    """The inverse of ``flattened``: dotted names as the nested groups a params file writes."""
    out: dict[str, Any] = {}
    for name, value in parameters.items():
        *groups, leaf = name.split(".")
        level = out
        for group in groups:
            level = level.setdefault(group, {})
        level[leaf] = value
    return out


def config_path(value: str, default_name: str) -> str:
    """A config-file parameter: the given path, or the package's ``config/<default_name>`` when empty."""
    return value or str(config_file(default_name))


REALTIME_SPEC = ParameterSpec("realtime_priority", 0, "SCHED_FIFO priority of the node's process, 1-98 (0: the "
                              "normal scheduler); needs CAP_SYS_NICE or an rtprio limit, else a warning; see "
                              "control/realtime.py", 0, 98)
"""Declared by every node on the real-time path; ``spin_nodes`` applies it when the node runs as a process."""

CAN_SPECS = [REALTIME_SPEC,
    ParameterSpec("robot_config", "", "robot description YAML; empty: the package's config/robot.yaml"),
    ParameterSpec("drives_config", "", "drive layout YAML; empty: the package's config/drives.yaml"),
    ParameterSpec("can_interface", "socketcan", "python-can interface: socketcan on the robot (or vcan), unix "
                  "between processes on one machine, virtual within one process"),
    ParameterSpec("wheel_bus_channel", "can0", "CAN channel of the wheel drives"),
    ParameterSpec("arm_bus_channel", "can1", "CAN channel of the arm drives"),
    ParameterSpec("control_rate", 250.0, "control and feedback rate (Hz), for the bus-load check", 1.0, 2000.0),
]
"""Parameters every node on the CAN bus declares (same names everywhere, so one params file sets them)."""


def on_tunable_change(node: Node, specs: list[ParameterSpec], values: dict[str, Any],
                      apply: Callable[[dict[str, Any]], None],
                      foreign_allowed: Callable[[], bool] = lambda: True) -> None:
    """Accept run-time changes of ``specs``' tunable parameters: checked per row, then ``apply(changes)``
    (which raises ``ValueError`` to refuse); ``values`` (the node's ``declare`` dict) follows accepted ones.
    A parameter not in ``specs`` (rclpy's own: ``use_sim_time``, which would switch the clock every age is
    judged by) is refused unless ``foreign_allowed()`` (a controller: only while it drives nothing)."""
    rows = {spec.name: spec for spec in specs}

    def check(parameters: list[Parameter]) -> SetParametersResult:
        changes: dict[str, Any] = {}
        try:
            for parameter in parameters:
                spec = rows.get(parameter.name)
                if spec is None:
                    if not foreign_allowed():
                        raise ValueError(f"{parameter.name} is not this node's to change while it is active "
                                         "(deactivate it first)")
                    continue            # rclpy's own (use_sim_time), while that is safe
                if not spec.tunable:
                    raise ValueError(f"{parameter.name} is set at start only")
                value = list(parameter.value) if spec.is_list else parameter.value
                if not spec.accepts(value):
                    raise spec.rejection(node.get_name(), value)
                changes[spec.name] = value
            if changes:
                apply(changes)
        except ValueError as exc:
            node.get_logger().warning(f"parameter change refused: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        values.update(changes)
        if changes:
            node.get_logger().info(f"parameters changed: {changes}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
