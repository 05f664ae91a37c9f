"""The fake hardware's true robot has one copy, config/fake_hardware.yaml, whichever way the fake is run."""
from __future__ import annotations

import pytest
import yaml

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.nodes.fake_hardware import specs
from mobmanip_ros.resources import config_file
from mobmanip_ros.sim.closed_loop import fake_hardware_plant
from mobmanip_ros.sim.true_robot import TRUTH_KEYS, _truth


def config_section(name: str, node: str) -> dict:
    return yaml.safe_load(config_file(name).read_text()).get(f"/**/{node}", {}).get("ros__parameters", {})


def test_the_node_defaults_and_the_offline_plant_are_the_config_file_and_no_other_file_repeats_it() -> None:
    truth = config_section("fake_hardware.yaml", "fake_hardware")
    defaults = {spec.name: spec.default for spec in specs()}
    assert {key: defaults[key] for key in TRUTH_KEYS} == {key: truth[key] if isinstance(truth[key], float)
                                                          else tuple(truth[key]) for key in TRUTH_KEYS}
    assert truth["payload_mass"] > 0 and any(k != 1.0 for k in truth["torque_constant_scale"])   # it differs
    plant = fake_hardware_plant()
    assert plant.payload_mass == truth["payload_mass"]
    assert plant.arm_coulomb_friction.tolist() == truth["arm_coulomb_friction"]
    # The one-process composition loads sim.yaml instead of the node's file: no other file restates the truth.
    for path in config_file("fake_hardware.yaml").parent.glob("*.yaml"):
        if path.name != "fake_hardware.yaml":
            for section in (yaml.safe_load(path.read_text()) or {}).values():
                if isinstance(section, dict):
                    assert not set(TRUTH_KEYS) & set(section.get("ros__parameters", {})), path.name


def test_a_config_without_the_truth_is_refused_naming_what_is_missing() -> None:
    with pytest.raises(ConfigError, match="payload_mass"):
        _truth({"/**/fake_hardware": {"ros__parameters": {"seed": 1}}})
    with pytest.raises(ConfigError, match="ros__parameters"):
        _truth({"something": 1})
    good = config_section("fake_hardware.yaml", "fake_hardware")
    for key, bad in (("payload_mass", float("nan")), ("payload_com", "up"), ("arm_viscous_friction", [0.8, None]),
                     ("calibration_mass", True)):
        with pytest.raises(ConfigError, match=key):
            _truth({"/**/fake_hardware": {"ros__parameters": {**good, key: bad}}})


def test_an_integer_in_the_file_is_still_a_float_parameter() -> None:
    # A ROS parameter's type follows its default's: "payload_mass: 2" must not make later 2.5 overrides refused.
    good = config_section("fake_hardware.yaml", "fake_hardware")
    truth = _truth({"/**/fake_hardware": {"ros__parameters": {**good, "payload_mass": 2, "payload_com": [0, 0, 1]}}})
    assert type(truth["payload_mass"]) is float and truth["payload_mass"] == 2.0
    assert all(type(x) is float for x in truth["payload_com"])


def test_a_bad_truth_file_fails_the_start_not_the_import(monkeypatch, tmp_path) -> None:
    """The node's module imports without reading config/fake_hardware.yaml; a bad file is a ConfigError naming it
    when the node declares its parameters (spin_nodes' one ``error:`` line), not a traceback at import."""
    import importlib

    from mobmanip_ros.nodes import fake_hardware
    from mobmanip_ros.sim import true_robot
    bad = tmp_path / "fake_hardware.yaml"
    bad.write_text("/**/fake_hardware: {ros__parameters: {payload_mass: heavy}}\n")
    monkeypatch.setattr(true_robot, "config_file", lambda name: bad)
    true_robot.true_robot.cache_clear()
    module = importlib.reload(fake_hardware)
    try:
        with pytest.raises(ConfigError, match="fake_hardware.yaml"):
            module.specs()
    finally:
        monkeypatch.undo()
        true_robot.true_robot.cache_clear()
        importlib.reload(fake_hardware)
