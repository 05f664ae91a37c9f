"""declare(): every refused value is one ConfigError naming node, parameter, value and what is allowed."""
from __future__ import annotations

import importlib
import math
from collections.abc import Iterator
from typing import Any

import pytest
import rclpy
from rclpy.node import Node
from rclpy.parameter import Parameter

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.ros.can_feedback_node import FEEDBACK_SPECS
from mobmanip_ros.ros.parameters import CAN_SPECS, ParameterSpec, declare

SPECS = [
    ParameterSpec("gain", 8.0, "a ranged float", 1e-6, 1e4),
    ParameterSpec("offset", 0.0, "an unranged float"),
    ParameterSpec("pose", [0.0, 0.0, 0.0], "an unranged float list", length=3),
    ParameterSpec("kp", [1.0, 1.0, 1.0], "a ranged float list", 0.0, 10.0, length=3),
    ParameterSpec("windows", [], "an empty float list", array_of=float),
    ParameterSpec("seed", 1, "a ranged integer", 0, 10),
    ParameterSpec("enabled", True, "a boolean"),
]
NODE_MODULES = ("fake_hardware", "wheel_odometry", "arm_joint_state", "task_arbitration", "hybrid_controller",
                "bag_recorder", "excitation_player")


@pytest.fixture
def context(ros_domain: int) -> Iterator[rclpy.Context]:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    yield context
    context.try_shutdown()


def declared(context: rclpy.Context, **overrides: Any) -> dict[str, Any]:
    node = Node("checked", context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    try:
        return declare(node, SPECS)
    finally:
        node.destroy_node()


def test_defaults_and_good_overrides_pass(context: rclpy.Context) -> None:
    values = declared(context, gain=1e4, pose=[1.0, -2.0, 3.0], kp=[0.0, 10.0, 5.0], windows=[1.0, 2.0], seed=10)
    assert values == {"gain": 1e4, "offset": 0.0, "pose": [1.0, -2.0, 3.0], "kp": [0.0, 10.0, 5.0],
                      "windows": [1.0, 2.0], "seed": 10, "enabled": True}
    assert declared(context)["windows"] == []


@pytest.mark.parametrize(("name", "value", "shown", "allowed"), [
    ("gain", -1.0, "-1.0", "a finite float in [1e-06, 10000.0]"),
    ("gain", math.nan, "nan", "a finite float in [1e-06, 10000.0]"),
    ("gain", "fast", "'fast'", "a finite float in [1e-06, 10000.0]"),
    ("gain", 8, "8", "a finite float in [1e-06, 10000.0] (write floats with a decimal point"),
    ("offset", math.inf, "inf", "a finite float"),
    ("offset", -math.inf, "-inf", "a finite float"),
    ("pose", [math.nan, 0.0, 0.0], "[nan, 0.0, 0.0]", "a list of 3 finite floats"),
    ("pose", [0.0, math.inf, 0.0], "[0.0, inf, 0.0]", "a list of 3 finite floats"),
    ("pose", [0.0, 0.0], "[0.0, 0.0]", "a list of 3 finite floats"),
    ("pose", [0, 0, 0], "[0, 0, 0]", "a list of 3 finite floats (write floats with a decimal point"),
    ("kp", [1.0, 10.5, 1.0], "[1.0, 10.5, 1.0]", "a list of 3 finite floats, each in [0.0, 10.0]"),
    ("windows", [1.0, math.nan], "[1.0, nan]", "a list of any number of finite floats"),
    ("seed", 11, "11", "an integer in [0, 10]"),
    ("seed", 1.5, "1.5", "an integer in [0, 10]"),
    ("enabled", "yes", "'yes'", "a boolean"),
])
def test_refused_value_is_one_config_error_naming_everything(context: rclpy.Context, name: str, value: Any,
                                                             shown: str, allowed: str) -> None:
    with pytest.raises(ConfigError) as refused:
        declared(context, **{name: value})
    assert str(refused.value).startswith(f"checked: parameter {name} = {shown} is not allowed: expected {allowed}")


def node_specs() -> dict[str, list[ParameterSpec]]:
    """Every node's parameter table, with the shared CAN and feedback rows."""
    tables = {"CAN_SPECS": CAN_SPECS, "FEEDBACK_SPECS": FEEDBACK_SPECS}
    for name in NODE_MODULES:
        module = importlib.import_module(f"mobmanip_ros.nodes.{name}")
        tables[name] = getattr(module, "SPECS", [])
    return tables


def test_every_float_parameter_has_a_range() -> None:
    unranged = [f"{table}.{spec.name}" for table, specs in node_specs().items() for spec in specs
                if spec.element_type is float and spec.low is None]
    assert not unranged, f"float parameters without low/high: {', '.join(unranged)}"
