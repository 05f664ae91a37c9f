"""Arm and whole-body kinematics (Eq. 4-7, 18) against UR5e geometry, a second DH implementation
and finite differences."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mobmanip_ros.core.errors import NonFiniteInputError
from mobmanip_ros.core.odometry import apply_body_displacement, integrate_twist
from mobmanip_ros.core.robot_model import placement_se3


def standard_dh(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d], [0, 0, 0, 1]])


def modified_dh(theta, d, a_prev, alpha_prev):
    """Eq. 5 of the paper (Craig's modified DH)."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha_prev), np.sin(alpha_prev)
    return np.array([[ct, -st, 0, a_prev], [st * ca, ct * ca, -sa, -d * sa], [st * sa, ct * sa, ca, d * ca],
                     [0, 0, 0, 1]])


# Universal Robots' published UR5e DH table (the same numbers as Table 2, d4 = 0.1333).
UR5E = dict(d=[0.1625, 0, 0, 0.1333, 0.0997, 0.0996], a=[0, -0.425, -0.3922, 0, 0, 0],
            alpha=[np.pi / 2, 0, 0, np.pi / 2, -np.pi / 2, 0])


def ur5e_flange(q, rule=standard_dh):
    t = np.eye(4)
    for i in range(6):
        t = t @ rule(q[i], UR5E["d"][i], UR5E["a"][i], UR5E["alpha"][i])
    return t


def test_zero_pose_is_ur5e_published_zero_pose(kinematics) -> None:
    # At q = 0 a UR5e lies stretched along -x of its base: x = a2 + a3, y = -(d4 + d6), z = d1 - d5.
    pose = kinematics.arm_tcp_pose(np.zeros(6))
    np.testing.assert_allclose(pose.translation, [-0.8172, -0.2329, 0.0628], atol=1e-12)


def test_table_2_is_standard_dh_not_modified(kinematics) -> None:
    # Read as modified DH (Eq. 4-5) the same table gives another robot: the zero pose moves by decimetres.
    modified = ur5e_flange(np.zeros(6), modified_dh)[:3, 3]
    assert np.linalg.norm(modified - kinematics.arm_tcp_pose(np.zeros(6)).translation) > 0.1


def test_arm_matches_second_dh_implementation(kinematics, rng) -> None:
    for q in rng.uniform(-np.pi, np.pi, size=(25, 6)):
        reference = ur5e_flange(q)
        pose = kinematics.arm_tcp_pose(q)
        np.testing.assert_allclose(pose.translation, reference[:3, 3], atol=1e-9)
        np.testing.assert_allclose(pose.rotation, reference[:3, :3], atol=1e-9)


def test_whole_body_chain_eq7(kinematics, robot_config, rng) -> None:
    mount = placement_se3(robot_config.arm.mount)
    for _ in range(10):
        base = rng.uniform([-3, -3, -np.pi], [3, 3, np.pi])
        q = rng.uniform(-np.pi, np.pi, 6)
        world_platform = pin.SE3(pin.utils.rotate("z", base[2]), np.array([base[0], base[1], 0.0]))
        expected = world_platform * mount * kinematics.arm_tcp_pose(q)
        assert kinematics.tcp_pose(base, q).isApprox(expected, 1e-10)


def tcp_after(kinematics, base, q, rates, t):
    """TCP pose after driving the actuators at ``rates`` for ``t`` seconds (t may be negative)."""
    moved_base = apply_body_displacement(base, kinematics.mecanum.body_twist(rates[:4]) * t)
    return kinematics.tcp_pose(moved_base, q + rates[4:] * t)


def test_whole_body_jacobian_against_finite_differences(kinematics, rng) -> None:
    eps = 1e-6
    for _ in range(10):
        base = rng.uniform([-1, -1, -np.pi], [1, 1, np.pi])
        q = rng.uniform(-np.pi, np.pi, 6)
        rates = rng.normal(size=10)

        plus, minus = (tcp_after(kinematics, base, q, rates, t) for t in (eps, -eps))
        linear = (plus.translation - minus.translation) / (2 * eps)
        angular = pin.log3(plus.rotation @ minus.rotation.T) / (2 * eps)
        twist = kinematics.whole_body_jacobian(base, q) @ rates
        np.testing.assert_allclose(twist, np.concatenate([linear, angular]), atol=1e-6)


def test_task_jacobians(kinematics, rng) -> None:
    base, q = np.array([0.3, -0.2, 1.0]), rng.uniform(-1, 1, 6)
    jmm = kinematics.whole_body_jacobian(base, q)
    assert jmm.shape == (6, 10)
    np.testing.assert_allclose(kinematics.tcp_position_jacobian(base, q), jmm[:3])
    rates = rng.normal(size=10)
    platform_rates = kinematics.platform_pose_jacobian(base[2]) @ rates
    eps = 1e-6
    moved = integrate_twist(base, kinematics.mecanum.body_twist(rates[:4]), eps)
    np.testing.assert_allclose(platform_rates, (moved - base) / eps, atol=1e-5)


def test_rejects_non_finite_state(kinematics) -> None:
    with pytest.raises(NonFiniteInputError, match="q_arm"):
        kinematics.tcp_pose([0, 0, 0], [0, 0, np.nan, 0, 0, 0])
    with pytest.raises(NonFiniteInputError, match="base_pose"):
        kinematics.whole_body_jacobian([np.inf, 0, 0], np.zeros(6))


def test_planner_jacobians_are_the_checked_ones_stacked(kinematics, rng) -> None:
    for _ in range(2):
        base, q = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]), rng.uniform(-1, 1, 6)
        jmm = kinematics.whole_body_jacobian(base, q)
        expected = np.vstack([jmm[:3], kinematics.platform_pose_jacobian(base[2]), jmm[3:]])
        np.testing.assert_allclose(kinematics.task_jacobians_unchecked(base, q), expected, atol=1e-14)
        pose = kinematics.tcp_pose_unchecked(base, q)
        np.testing.assert_allclose(pose.homogeneous, kinematics.tcp_pose(base, q).homogeneous, atol=1e-14)
