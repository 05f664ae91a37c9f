"""Traction estimate: Eq. 16 with equal slip on the wheels, recovered from localised vs odometric motion."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.traction import TractionEstimator


@pytest.fixture
def mecanum(robot_config) -> MecanumKinematics:
    p = robot_config.platform
    return MecanumKinematics(p.wheel_radius, p.half_wheelbase, p.half_track)


def test_equal_slip_gives_one_minus_the_slip_ratio(mecanum, robot_config, rng) -> None:
    p = robot_config.platform
    estimator = TractionEstimator(p.half_wheelbase + p.half_track)
    slip = np.full(4, 0.8)
    for _ in range(500):
        wheels = rng.normal(0.0, 4.0, 4)
        true = mecanum.body_twist_with_slip(wheels, slip)           # what the platform does (Eq. 16)
        estimate = estimator.update(true, mecanum.body_twist(wheels) + rng.normal(0, 0.002, 3), 0.004)
    assert estimate == pytest.approx(0.2, abs=0.01)


def test_holds_at_rest_and_stays_in_bounds(robot_config) -> None:
    estimator = TractionEstimator(0.9, floor=0.1)
    estimator.update([0.0, 0.0, 0.0], [0.001, 0.0, 0.0], 0.004)      # barely moving: no information
    assert estimator.traction == 1.0
    for _ in range(1000):
        estimator.update([-0.2, 0.0, 0.0], [0.2, 0.0, 0.0], 0.004)  # moving backwards: clipped to the floor
    assert estimator.traction == pytest.approx(0.1, abs=1e-3)
    with pytest.raises(ValueError):
        estimator.update([np.nan, 0, 0], [0.2, 0, 0], 0.004)
