"""The planner as task_arbitration runs it, without ROS: built from the node's parameters, and one period on
each measured sample (Eq. 24-26, ``PlannerFeed.period``), so the node and the simulated-time loops share one copy.

On the first sample, on fresh state after stale, and while the controller does not track, the reference is
re-seeded at rest on the measurement (the controller arms on where the robot is, and motion restarts from
there within the planner's limits). While it tracks, a reference that strayed from the measurement by more
than ``resync_threshold`` (rad or m) restarts from it, and a wheel far behind its reference angle gets the
reference moved to it.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.arbitration import PlannerParameters, WholeBodyPlanner
from mobmanip_ros.core.criteria import SwitchingParameters
from mobmanip_ros.core.models import whole_body_kinematics
from mobmanip_ros.core.robot_config import RobotConfig

WHEEL_REBASE_FACTOR = 10.0
"""A wheel this many resync thresholds (rad) behind its reference gets its reference angle moved to it."""


SWITCHING_PARAMETERS = ("reach", "reach_hysteresis", "mu_max", "mu_hysteresis", "max_tcp_time", "psi_rate")
"""task_arbitration's parameters that are ``SwitchingParameters``' fields, by the same names."""
PLANNER_PARAMETERS = ("tcp_gain", "tcp_max_speed", "orientation_gain", "orientation_max_speed", "base_gain",
                      "base_max_speed", "base_max_yaw_rate", "posture_gain", "wheel_max_acceleration",
                      "joint_max_acceleration", "velocity_scale", "position_tolerance", "orientation_tolerance",
                      "base_standoff", "priority_formulation")
"""Those that are ``PlannerParameters``' fields, by the same names (by keyword: no two can be swapped)."""


def planner_parameters(p: Mapping[str, Any], posture: NDArray) -> PlannerParameters:
    """task_arbitration's parameters (SI, as config/task_arbitration.yaml names them) as the planner's."""
    switching = SwitchingParameters(**{name: p[name] for name in SWITCHING_PARAMETERS})
    return PlannerParameters(**{name: p[name] for name in PLANNER_PARAMETERS}, posture=tuple(float(v) for v in posture),
                             switching=switching)


def planner_from_parameters(robot: RobotConfig, p: Mapping[str, Any], posture: NDArray) -> WholeBodyPlanner:
    """The whole-body planner with robot.yaml's velocity and joint limits."""
    pl = robot.platform
    limits = np.concatenate([np.full(4, pl.wheel_velocity_limit), robot.arm.velocity_limit])
    return WholeBodyPlanner(whole_body_kinematics(robot), planner_parameters(p, posture), limits,
                            robot.arm.position_limit)


class PlannerFeed:
    """One planner period on a measured sample: actuator positions (4 wheels, 6 joints) and the platform pose."""

    def __init__(self, planner: WholeBodyPlanner, resync_threshold: float) -> None:
        self.planner = planner
        self.resync_threshold = resync_threshold

    def hold(self, position: NDArray, base: NDArray) -> None:
        """The reference at rest on the measurement (the controller does not track, or state was stale)."""
        self.planner.reset(position[:4], position[4:], base)

    def period(self, dt: float, position: NDArray, base: NDArray, tracking: bool, restart: bool,
               traction: Callable[[], float] = lambda: 1.0) -> float | None:
        """One period on a measured sample: re-seeded at rest on it when ``restart`` (the first sample, fresh state
        after stale) or while the controller does not track; stepped while it tracks (``traction()`` is asked only
        then). The resync gap of ``step``, or None."""
        if restart or not tracking:
            self.hold(position, base)
        return self.step(dt, position, base, traction()) if tracking else None

    def step(self, dt: float, position: NDArray, base: NDArray, traction: float = 1.0) -> float | None:
        """Advance the planner ``dt``; the measured gap (rad or m) if the reference had to restart from the
        measurement first, else None."""
        planner, threshold = self.planner, self.resync_threshold
        gap = max(float(np.max(np.abs(position[4:] - planner.position[4:]))),
                  float(np.linalg.norm(base[:2] - planner.base_pose[:2])))
        restarted = gap > threshold
        if restarted:
            self.hold(position, base)
        elif np.max(np.abs(position[:4] - planner.position[:4])) > WHEEL_REBASE_FACTOR * threshold:
            planner.rebase_wheels(position[:4])
        planner.step(dt, measured=(base, position[4:]), traction=traction)
        return gap if restarted else None
