"""Arm (Eq. 8, 31), platform (Eq. 9-10) and combined (Eq. 11) dynamics against first principles."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mobmanip_ros.core.dynamics import CombinedDynamics
from mobmanip_ros.core.errors import NonFiniteInputError


def random_state(rng):
    return rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6), rng.normal(size=6)


def test_mass_matrix_symmetric_positive_definite(arm_dynamics, rng) -> None:
    for _ in range(20):
        h = arm_dynamics.mass_matrix(rng.uniform(-np.pi, np.pi, 6))
        np.testing.assert_allclose(h, h.T, atol=1e-14)
        assert np.linalg.eigvalsh(h).min() > 0


def test_mass_matrix_and_coriolis_consistent_with_rnea(arm_dynamics, rng) -> None:
    for _ in range(10):
        q, v, a = random_state(rng)
        g = arm_dynamics.gravity(q)
        np.testing.assert_allclose(arm_dynamics.mass_matrix(q) @ a, arm_dynamics.inverse_dynamics(q, 0 * v, a) - g,
                                   atol=1e-10)
        np.testing.assert_allclose(arm_dynamics.coriolis_matrix(q, v) @ v,
                                   arm_dynamics.inverse_dynamics(q, v, 0 * a) - g, atol=1e-10)
        tau = arm_dynamics.inverse_dynamics(q, v, a)
        np.testing.assert_allclose(arm_dynamics.forward_dynamics(q, v, tau), a, atol=1e-8)


def test_h_dot_minus_2c_is_skew(arm_dynamics, rng) -> None:
    eps = 1e-6
    q, v, _ = random_state(rng)
    h_dot = (arm_dynamics.mass_matrix(q + v * eps) - arm_dynamics.mass_matrix(q - v * eps)) / (2 * eps)
    n = h_dot - 2 * arm_dynamics.coriolis_matrix(q, v)
    np.testing.assert_allclose(n, -n.T, atol=1e-6)


def test_gravity_is_gradient_of_potential_energy(arm_dynamics, rng) -> None:
    model = arm_dynamics.model
    model_data = model.createData()

    def potential(q):
        pin.forwardKinematics(model, model_data, q)
        g = model.gravity.linear
        return -sum(model.inertias[j].mass * g @ model_data.oMi[j].act(model.inertias[j].lever)
                    for j in range(1, model.njoints))

    eps = 1e-6
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, 6)
        grad = [(potential(q + eps * e) - potential(q - eps * e)) / (2 * eps) for e in np.eye(6)]
        np.testing.assert_allclose(arm_dynamics.gravity(q), grad, atol=1e-6)


def test_regressor_times_parameters_is_rnea(arm_dynamics, rng) -> None:
    params = arm_dynamics.inertial_parameters()
    assert params.shape == (66,)
    for _ in range(10):
        q, v, a = random_state(rng)
        np.testing.assert_allclose(arm_dynamics.regressor(q, v, a) @ params, arm_dynamics.inverse_dynamics(q, v, a),
                                   atol=1e-9)


def test_arm_gravity_at_zero_pose_from_statics(arm_dynamics, robot_config) -> None:
    # Stretched horizontally (q = 0) the shoulder lift joint holds every distal link's weight at its lever.
    g = 9.81
    tau = arm_dynamics.gravity(np.zeros(6))
    q0_coms = []
    model, data = arm_dynamics.model, arm_dynamics.model.createData()
    pin.forwardKinematics(model, data, np.zeros(6))
    shoulder = data.oMi[2].translation
    for j in range(2, 7):
        q0_coms.append((model.inertias[j].mass, data.oMi[j].act(model.inertias[j].lever)))
    # Joint 2 axis at q = 0 is the base's -y axis (DH alpha1 = +pi/2): moment = sum m g (x - x_shoulder) about -y.
    axis = data.oMi[2].rotation[:, 2]
    moment = sum(np.cross(c - shoulder, m * np.array([0, 0, -g])) for m, c in q0_coms) @ axis
    assert tau[1] == pytest.approx(-moment, rel=1e-9)
    assert abs(tau[1]) > 50.0  # a horizontal UR5e arm: tens of N m at the shoulder


def paper_eq9_mass_matrix(m, jz, jw, r, k):
    """Eq. 9's A, B, C, D with (W+L)^2 (the printed (W+L) is dimensionally wrong), order FL, FR, RL, RR."""
    rot = jz * r**2 / (16 * k**2)
    a, b, c, d = rot + m * r**2 / 8 + jw, -rot, rot, m * r**2 / 8 - rot
    return np.array([[a, b, c, d], [b, a, d, c], [c, d, a, b], [d, c, b, a]])


def test_platform_mass_matrix_matches_corrected_eq9(platform_dynamics, mecanum) -> None:
    k = mecanum.half_track + mecanum.half_wheelbase
    paper = paper_eq9_mass_matrix(platform_dynamics.translating_mass, platform_dynamics.yaw_inertia,
                                  platform_dynamics.wheel_inertia, mecanum.wheel_radius, k)
    a_to_d_as_fl_fr_rl_rr = [0, 3, 1, 2]
    ours = platform_dynamics.mass_matrix()[np.ix_(a_to_d_as_fl_fr_rl_rr, a_to_d_as_fl_fr_rl_rr)]
    np.testing.assert_allclose(ours, paper, rtol=1e-12)


def test_platform_kinetic_energy_is_lagrangian(platform_dynamics, mecanum, rng) -> None:
    for twist in rng.normal(size=(10, 3)):
        rates = mecanum.wheel_rates(twist)
        energy = 0.5 * rates @ platform_dynamics.mass_matrix() @ rates
        expected = 0.5 * (platform_dynamics.translating_mass * (twist[0]**2 + twist[1]**2)
                          + platform_dynamics.yaw_inertia * twist[2]**2
                          + platform_dynamics.wheel_inertia * rates @ rates)
        assert energy == pytest.approx(expected, rel=1e-12)


def test_the_wheels_internal_mode_moves_nothing_but_the_wheels(platform_dynamics, mecanum, rng) -> None:
    mode = platform_dynamics.internal_mode()
    # The printed J_c (R/4 [[1,1,1,1], [-1,1,-1,1], [-1,-1,1,1]/(W+L)], A-D) annuls (1, -1, -1, 1): wheels A and D
    # against B and C; only the wheels' own inertia resists it (the Lagrangian's J_w |theta_d|^2 term).
    expected = np.array([1.0, -1.0, -1.0, 1.0]) / 2.0
    assert abs(mode.direction @ expected) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(mecanum.forward_matrix @ mode.direction, 0.0, atol=1e-15)
    np.testing.assert_allclose(platform_dynamics.mass_matrix() @ mode.direction,
                               platform_dynamics.wheel_inertia * mode.direction, rtol=1e-12)
    # J_w over a wheel's inertia in the platform's motions, the diagonal of the corrected Eq. 9:
    # (R/4)^2 (2 m + J_z / (W+L)^2) + J_w.
    m, j_z, j_w = platform_dynamics.translating_mass, platform_dynamics.yaw_inertia, platform_dynamics.wheel_inertia
    diagonal = (mecanum.wheel_radius / 4) ** 2 * (2 * m + j_z / (mecanum.half_track + mecanum.half_wheelbase) ** 2)
    assert mode.scale == pytest.approx(j_w / (diagonal + j_w), rel=1e-12)
    assert 0.05 < mode.scale < 0.15
    # Torques that drive the platform (J_c^T F: a force on the body) pass unchanged; the internal part is scaled.
    for force in rng.normal(size=(5, 3)):
        moving = mecanum.forward_matrix.T @ force
        np.testing.assert_allclose(mode.apply(moving), moving, atol=1e-12)
        np.testing.assert_allclose(mode.apply(moving + 2.0 * expected), moving + 2.0 * mode.scale * expected,
                                   atol=1e-12)


def test_platform_inverse_dynamics_eq10(platform_dynamics, mecanum) -> None:
    # Steady forward drive: only friction and rolling resistance; reversing flips both.
    rates = mecanum.wheel_rates([1.0, 0.0, 0.0])
    steady = platform_dynamics.inverse_dynamics(rates, np.zeros(4))
    np.testing.assert_allclose(steady, platform_dynamics.viscous_friction * rates
                               + platform_dynamics.rolling_torque * np.tanh(rates / platform_dynamics.sign_velocity))
    np.testing.assert_allclose(platform_dynamics.inverse_dynamics(-rates, np.zeros(4)), -steady)
    # Accelerating forward at 1 m/s^2 needs m R / 4 per wheel (Newton), plus wheel spin-up.
    acc = mecanum.wheel_rates([1.0, 0.0, 0.0])
    tau = platform_dynamics.inverse_dynamics(np.zeros(4), acc)
    r = mecanum.wheel_radius
    np.testing.assert_allclose(tau, platform_dynamics.translating_mass * r / 4 + platform_dynamics.wheel_inertia / r)


def test_combined_model_eq11_is_block_diagonal(platform_dynamics, arm_dynamics, rng) -> None:
    combined = CombinedDynamics(platform_dynamics, arm_dynamics)
    q, v, a = random_state(rng)
    wv, wa = rng.normal(size=4), rng.normal(size=4)
    tau = combined.inverse_dynamics(q, np.concatenate([wv, v]), np.concatenate([wa, a]))
    np.testing.assert_allclose(tau[:4], platform_dynamics.inverse_dynamics(wv, wa))
    np.testing.assert_allclose(tau[4:], arm_dynamics.inverse_dynamics(q, v, a))
    m = combined.mass_matrix(q)
    assert np.all(m[:4, 4:] == 0) and np.all(m[4:, :4] == 0)


def test_rejects_non_finite(arm_dynamics) -> None:
    with pytest.raises(NonFiniteInputError):
        arm_dynamics.inverse_dynamics(np.zeros(6), [0, 0, 0, np.nan, 0, 0], np.zeros(6))


def test_hot_path_terms_are_eq11_with_the_coriolis_matrix_at_the_measured_rate(platform_dynamics, arm_dynamics,
                                                                               rng) -> None:
    combined = CombinedDynamics(platform_dynamics, arm_dynamics)
    q, v, a = random_state(rng)
    rates, v_ref = rng.normal(size=4), rng.normal(size=6)
    friction = arm_dynamics.with_parameters(arm_dynamics.inertial_parameters(), np.full(6, 0.3), np.full(6, 0.7))
    for arm in (arm_dynamics, friction):
        m = combined.mass_matrix_unchecked(q, arm)
        np.testing.assert_array_equal(m[4:, 4:], arm.mass_matrix(q))
        np.testing.assert_array_equal(m[:4, :4], platform_dynamics.mass_matrix())
        assert np.all(m[:4, 4:] == 0) and np.all(m[4:, :4] == 0)
        bias = combined.bias_unchecked(q, v, np.concatenate([rates, v_ref]), arm)
        np.testing.assert_allclose(bias[4:], arm.coriolis_matrix(q, v) @ v_ref + arm.gravity(q) + arm.friction(v_ref),
                                   atol=1e-12)
        np.testing.assert_allclose(bias[:4], platform_dynamics.inverse_dynamics(rates, np.zeros(4)), atol=1e-12)
    np.testing.assert_array_equal(combined.mass_matrix_unchecked(q), combined.mass_matrix(q))
    with pytest.raises(ValueError):           # fixed at construction: the hot path's "no friction" stays true
        arm_dynamics.viscous_friction[0] = 1.0
