"""Robot description: Table 2 loads; bad files are refused with the key named."""
from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.core.robot_config import load_robot_config, robot_config_from_dict
from mobmanip_ros.resources import config_file


@pytest.fixture
def raw() -> dict:
    return yaml.safe_load(config_file("robot.yaml").read_text())


def test_table_2_values_load(robot_config) -> None:
    # Paper Table 2: masses, d1, a2, a3, platform mass and wheel diameter.
    np.testing.assert_allclose(robot_config.arm.mass, [3.761, 8.058, 2.846, 1.37, 1.3, 0.365])
    assert robot_config.arm.dh_d[0] == 0.1625 and robot_config.arm.dh_a[1] == -0.425
    assert robot_config.arm.dh_a[2] == -0.3922
    assert robot_config.platform.mass == 36.7
    assert 2 * robot_config.platform.wheel_radius == pytest.approx(0.165)
    assert len(robot_config.actuator_names) == 10


@pytest.mark.parametrize("path, value, expected", [
    (("platform", "mass"), -1.0, "platform.mass: must be > 0"),
    (("platform", "wheel_radius"), 0.0, "platform.wheel_radius: must be > 0"),
    (("arm", "mass"), [1.0, 2.0], "arm.mass: expected a list of 6 numbers"),
    (("arm", "dh", "a"), [0, 0, 0, 0, 0, "x"], "arm.dh.a.5: expected a finite number"),
    (("arm", "inertia_cylinder", "axis"), ["z", "x", "x", "z", "z", "w"], "arm.inertia_cylinder.axis"),
    (("platform", "wheel_names"), ["a", "a", "b", "c"], "platform.wheel_names: expected 4 distinct names"),
    (("gravity",), [0.0, 0.0, float("nan")], "gravity.2: expected a finite number"),
    (("arm", "home_posture"), [0.0, -1.5708, 3.3, -1.5708, -1.5708, 0.0],
     "arm.home_posture: beyond arm.position_limit"),
])
def test_bad_values_are_refused_with_their_key(raw, path, value, expected) -> None:
    data = copy.deepcopy(raw)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    with pytest.raises(ConfigError, match=expected.replace(".", r"\.")):
        robot_config_from_dict(data)


@pytest.mark.parametrize("path", [("arm", "dh"), ("platform", "half_track"), ("arm", "mount", "rpy")])
def test_missing_key_is_named(raw, path) -> None:
    data = copy.deepcopy(raw)
    node = data
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    with pytest.raises(ConfigError, match=r"\.".join(path) + ": missing key"):
        robot_config_from_dict(data)


def test_unreadable_file_names_the_file(tmp_path) -> None:
    bad = tmp_path / "robot.yaml"
    bad.write_text("arm: [unclosed")
    with pytest.raises(ConfigError, match="robot.yaml: cannot read robot config"):
        load_robot_config(bad)
