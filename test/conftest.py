"""Shared fixtures: the package's robot description and models built from it; and the ``live`` mark's check.

A test that runs a ROS graph or the stack's processes on the wall clock is ``live`` (its module says
``pytestmark = pytest.mark.live``): scripts/test runs those one at a time, after the others ran two at a time.
A test that is not marked and builds a graph fails at once, naming the mark, instead of sharing the machine
with another test's graph (what makes timing flaky on 2 cores)."""
from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
import pytest

from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_config import RobotConfig, load_robot_config
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.domains import DomainReservation

if TYPE_CHECKING:   # pinocchio's: imported where used, so that a venv without it still collects
    from mobmanip_ros.core.dynamics import ArmDynamics, PlatformDynamics
    from mobmanip_ros.core.kinematics import WholeBodyKinematics
    from mobmanip_ros.core.robot_model import RobotModel

ROS_AVAILABLE = importlib.util.find_spec("rclpy") is not None
"""False in ``scripts/test --compat``'s venv (apt's versions of the other dependencies, no ROS)."""


def from_apt_ros(module: str) -> bool:
    """Whether ``module`` is one that the robot gets from apt ROS and the compat venv leaves out: rclpy, the
    message and rosidl packages, and pinocchio (ros-jazzy-pinocchio; pip's pin >= 3.4 needs numpy >= 2)."""
    root = module.split(".")[0]
    return (root in ("rclpy", "pinocchio", "ament_index_python", "rpyutils", "launch", "launch_ros")
            or root.startswith("rosidl") or root.endswith(("_msgs", "_interfaces", "_srvs")))


class RosFreeModule(pytest.Module):
    """A test module that is skipped, naming the missing module, when it needs what only apt ROS provides and
    this venv has none of it; any other import error stays a collection error."""

    def _getobj(self):
        try:
            return super()._getobj()
        except self.CollectError as exc:
            cause = exc.__cause__
            if isinstance(cause, ModuleNotFoundError) and from_apt_ros(cause.name or ""):
                pytest.skip(f"needs {cause.name} (apt ROS on the robot), absent from this venv",
                            allow_module_level=True)
            raise


if not ROS_AVAILABLE:
    def pytest_pycollect_makemodule(module_path, parent):
        return RosFreeModule.from_parent(parent, path=module_path)

    def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
        skip = pytest.mark.skip(reason="needs_ros: starts processes that need apt ROS, absent from this venv")
        for item in items:
            if item.get_closest_marker("needs_ros") is not None:
                item.add_marker(skip)


@pytest.fixture(autouse=True)
def _graphs_only_in_live_tests(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    if request.node.get_closest_marker("live") is not None or not ROS_AVAILABLE:
        return
    from mobmanip_ros.ros.graph import RosGraph

    def refuse(*_args, **_kwargs) -> None:
        raise RuntimeError(f"{request.node.nodeid} builds a ROS graph: mark its module "
                           "'pytestmark = pytest.mark.live' (scripts/test runs those one at a time)")
    monkeypatch.setattr(RosGraph, "__init__", refuse)


def still(position: np.ndarray):
    """A reference profile that holds ``position`` (10 actuators)."""
    zero = np.zeros(10)
    return lambda t: (position, zero, zero)


def smooth_move(start: np.ndarray, delta: np.ndarray, duration: float):
    """From ``start`` by ``delta`` along a cosine in ``duration`` s, then still."""
    def profile(t: float):
        s = min(max(t / duration, 0.0), 1.0)
        w = np.pi / duration
        return (start + delta * 0.5 * (1 - np.cos(np.pi * s)), delta * 0.5 * w * np.sin(np.pi * s) * (s < 1),
                delta * 0.5 * w * w * np.cos(np.pi * s) * (s < 1))
    return profile


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS domain ID no other session on this machine is using, for the test's lifetime."""
    with DomainReservation() as domain_id:
        yield domain_id


@pytest.fixture(scope="session")
def robot_config() -> RobotConfig:
    return load_robot_config(config_file("robot.yaml"))


@pytest.fixture(scope="session")
def robot_model(robot_config: RobotConfig) -> RobotModel:
    from mobmanip_ros.core.robot_model import RobotModel
    return RobotModel.from_config(robot_config)


@pytest.fixture(scope="session")
def mecanum(robot_config: RobotConfig) -> MecanumKinematics:
    p = robot_config.platform
    return MecanumKinematics(p.wheel_radius, p.half_wheelbase, p.half_track)


@pytest.fixture(scope="session")
def kinematics(robot_model: RobotModel, mecanum: MecanumKinematics) -> WholeBodyKinematics:
    from mobmanip_ros.core.kinematics import WholeBodyKinematics
    return WholeBodyKinematics(robot_model, mecanum)


@pytest.fixture(scope="session")
def arm_dynamics(robot_model: RobotModel) -> ArmDynamics:
    from mobmanip_ros.core.dynamics import ArmDynamics
    return ArmDynamics(robot_model.arm)


@pytest.fixture(scope="session")
def platform_dynamics(robot_config: RobotConfig, mecanum: MecanumKinematics) -> PlatformDynamics:
    from mobmanip_ros.core.dynamics import PlatformDynamics
    return PlatformDynamics(robot_config, mecanum)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20221215)


@pytest.fixture(scope="session")
def robot_layout(robot_config: RobotConfig):
    from mobmanip_ros.hardware.drives import load_drive_layout
    return load_drive_layout(config_file("drives.yaml"), robot_config.actuator_names)
