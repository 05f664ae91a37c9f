"""task_arbitration's parameters: the posture within the arm's position limits of robot.yaml, the new goal
and tracking parameters range-checked; a refused value stops the node before it runs."""
from __future__ import annotations

import math

import numpy as np
import pytest
from harness import HOME

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.nodes.task_arbitration import SPECS, TaskArbitration
from mobmanip_ros.ros.graph import RosGraph

pytestmark = pytest.mark.live

HOME_LIST = HOME.tolist()


@pytest.mark.parametrize(("name", "value"), [
    ("posture", [math.inf, *HOME_LIST[1:]]),
    ("posture", [*HOME_LIST[:5], math.nan]),
    ("posture", [*HOME_LIST[:2], 3.2, *HOME_LIST[3:]]),          # the elbow's limit is pi (robot.yaml)
    ("posture", [7.0, *HOME_LIST[1:]]),                          # the pan's limit is 2 pi
    ("posture", HOME_LIST[:5]),                                  # 5 joints: neither 6 nor empty
    ("max_goal_distance", math.inf),
    ("max_goal_distance", 0.0),
    ("max_goal_future", -1.0),
    ("keep_out_margin", math.nan),
    ("controller_tracking_timeout", 0.0),
    ("rejection_warn_time", -1.0),
])
def test_refused_parameter_stops_the_node(name, value) -> None:
    with pytest.raises(ConfigError, match=f"parameter {name} = "), RosGraph([TaskArbitration], {name: value}):
        pass


def test_posture_at_the_limits_is_taken(robot_config) -> None:
    limits = robot_config.arm.position_limit
    posture = [float(limits[0]), -1.5708, -float(limits[2]), -1.5708, -1.5708, 0.0]
    with RosGraph([TaskArbitration], {"posture": posture}) as g:
        assert list(g.nodes["task_arbitration"].planner.params.posture) == posture


def test_without_a_posture_the_redundancy_is_drawn_to_the_robots_home_posture(robot_config) -> None:
    with RosGraph([TaskArbitration]) as g:
        planner = g.nodes["task_arbitration"].planner
        np.testing.assert_array_equal(planner._posture, robot_config.arm.home_posture)   # noqa: SLF001


def test_every_float_parameter_has_a_range() -> None:
    unranged = [s.name for s in SPECS if isinstance(s.default, float | list) and s.low is None]
    assert not unranged
