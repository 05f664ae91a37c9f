"""The generated URDF, parsed back by pinocchio, has the model's kinematics and dynamics."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

from mobmanip_ros.core.robot_model import TCP_FRAME
from mobmanip_ros.core.urdf import robot_urdf


@pytest.fixture(scope="module")
def urdf_model(robot_config):
    return pin.buildModelFromXML(robot_urdf(robot_config))


def arm_indices(model, names):
    return [model.joints[model.getJointId(n)].idx_q for n in names], \
        [model.joints[model.getJointId(n)].idx_v for n in names]


def test_urdf_arm_kinematics_and_dynamics_equal_model(urdf_model, robot_config, kinematics, arm_dynamics, rng) -> None:
    data = urdf_model.createData()
    iq, iv = arm_indices(urdf_model, robot_config.arm.joint_names)
    for _ in range(10):
        q_arm = rng.uniform(-np.pi, np.pi, 6)
        q = pin.neutral(urdf_model)
        q[iq] = q_arm
        pin.framesForwardKinematics(urdf_model, data, q)
        assert data.oMf[urdf_model.getFrameId(TCP_FRAME)].isApprox(kinematics.tcp_pose([0, 0, 0], q_arm), 1e-9)
        h = pin.crba(urdf_model, data, q)
        h = np.triu(h) + np.triu(h, 1).T
        # URDF has no field for rotor inertia (pinocchio's armature): add it back before comparing.
        expected = arm_dynamics.mass_matrix(q_arm) - np.diag(robot_config.arm.rotor_inertia)
        np.testing.assert_allclose(h[np.ix_(iv, iv)], expected, atol=1e-9)
        g = pin.computeGeneralizedGravity(urdf_model, data, q)
        np.testing.assert_allclose(g[iv], arm_dynamics.gravity(q_arm), atol=1e-9)


def test_urdf_wheels_and_total_mass(urdf_model, robot_config) -> None:
    data = urdf_model.createData()
    h = pin.crba(urdf_model, data, pin.neutral(urdf_model))
    for name in robot_config.platform.wheel_names:
        iv = urdf_model.joints[urdf_model.getJointId(name)].idx_v
        assert h[iv, iv] == pytest.approx(robot_config.platform.wheel_inertia)
    total = sum(i.mass for i in urdf_model.inertias)
    assert total == pytest.approx(robot_config.platform.mass + robot_config.arm.mass.sum())


def test_export_urdf_cli(tmp_path) -> None:
    out = tmp_path / "robot.urdf"
    subprocess.run([sys.executable, "-m", "mobmanip_ros.tools.export_urdf", "-o", str(out)], check=True)
    assert pin.buildModelFromUrdf(str(out)).nv == 10
