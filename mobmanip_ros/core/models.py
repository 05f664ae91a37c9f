"""The robot's kinematic and dynamic models, each built in exactly one place from its config (Table 2).

Every node, the offline loop, the experiments and the tools take their models from here, so a change of how
a model is built (a friction term, a frame) reaches all of them at once.
"""
from __future__ import annotations

from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics, PlatformDynamics
from mobmanip_ros.core.kinematics import WholeBodyKinematics
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.robot_model import RobotModel


def mecanum_kinematics(robot: RobotConfig) -> MecanumKinematics:
    """Eq. 1-3's wheel kinematics of the platform."""
    p = robot.platform
    return MecanumKinematics(p.wheel_radius, p.half_wheelbase, p.half_track)


def nominal_arm(robot: RobotConfig) -> ArmDynamics:
    """Eq. 8's arm dynamics on the nominal (Table 2) parameters, frictionless."""
    return ArmDynamics(RobotModel.from_config(robot).arm)


def combined_dynamics(robot: RobotConfig, arm: ArmDynamics | None = None) -> CombinedDynamics:
    """Eq. 11's platform-plus-arm dynamics (``arm``: the nominal one unless given)."""
    return CombinedDynamics(PlatformDynamics(robot, mecanum_kinematics(robot)), arm or nominal_arm(robot))


def whole_body_kinematics(robot: RobotConfig) -> WholeBodyKinematics:
    """Eq. 6-7 and 18: the whole body's forward kinematics and Jacobians."""
    return WholeBodyKinematics(RobotModel.from_config(robot), mecanum_kinematics(robot))
