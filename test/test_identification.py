"""Identification core (§4.1): Eq. 33-34 excitation, Eq. 32 base parameters, least squares, NMSE."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from home import HOME

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.current_calibration import calibrate_drives, payload_parameter_change
from mobmanip_ros.core.identification.estimation import (
    TABLE_1,
    base_parameters,
    consistent_full_parameters,
    full_parameters,
    identification_regressor,
    least_squares,
    nmse,
    stacked_regressor,
)
from mobmanip_ros.core.identification.excitation import FourierExcitation, optimise_excitation, scaled_to_limits
from mobmanip_ros.core.identification.pipeline import IdentificationError, identify, locate_excitation
from mobmanip_ros.core.robot_model import FLANGE_FRAME
from mobmanip_ros.sim.closed_loop import fake_hardware_plant

JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
          "wrist_3_joint")
POS, VEL, ACC = np.array([1.2, 0.6, 0.9, 1.2, 1.2, 1.5]), np.full(6, 1.5), np.full(6, 6.0)


@pytest.fixture(scope="module")
def base(arm_dynamics):
    return base_parameters(arm_dynamics)


@pytest.fixture(scope="module")
def true_arm(robot_model):
    """The fake hardware's arm: nominal links plus the payload, with its joint friction."""
    model = robot_model.arm.copy()
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    p = fake_hardware_plant()
    model.appendBodyToJoint(flange.parentJoint, pin.Inertia(p.payload_mass, flange.placement.act(p.payload_com),
                                                            np.zeros((3, 3))), pin.SE3.Identity())
    return ArmDynamics(model, p.arm_viscous_friction, p.arm_coulomb_friction)


def random_excitation(rng) -> FourierExcitation:
    return scaled_to_limits(FourierExcitation.from_free(rng.normal(size=2 * 6 * 4), 6, 5, 0.2 * np.pi, HOME),
                            POS, VEL, ACC)


def test_eq33_boundary_conditions_and_eq34_derivatives(rng) -> None:
    traj = random_excitation(rng)
    for t in (0.0, traj.period):
        q, qd, qdd = (x[0] for x in traj.sample(t))
        np.testing.assert_allclose(q, HOME, atol=1e-9)
        np.testing.assert_allclose(qd, 0.0, atol=1e-9)
        np.testing.assert_allclose(qdd, 0.0, atol=1e-9)
    t, h = np.linspace(0.5, 9.5, 7), 1e-5
    q_plus, qd_plus, _ = traj.sample(t + h)
    q_minus, qd_minus, _ = traj.sample(t - h)
    _, qd, qdd = traj.sample(t)
    np.testing.assert_allclose((q_plus - q_minus) / (2 * h), qd, atol=1e-6)
    np.testing.assert_allclose((qd_plus - qd_minus) / (2 * h), qdd, atol=1e-5)


def test_every_joint_touches_its_own_tightest_limit(rng) -> None:
    traj = random_excitation(rng)
    q, qd, qdd = traj.sample(np.linspace(0, traj.period, 400))
    ratios = np.array([np.max(np.abs(q - HOME), 0) / POS, np.max(np.abs(qd), 0) / VEL, np.max(np.abs(qdd), 0) / ACC])
    np.testing.assert_allclose(ratios.max(axis=0), 0.95, rtol=1e-6)
    # Eq. 33 still holds after the per-joint scaling: at rest at q_init at both ends.
    for x, target in zip(traj.sample(np.array([0.0, traj.period])), (HOME, 0.0, 0.0), strict=True):
        np.testing.assert_allclose(x, np.broadcast_to(target, x.shape), atol=1e-9)


def test_base_parameters_reproduce_the_full_model(arm_dynamics, true_arm, base, rng) -> None:
    assert 0 < base.rank < base.n_full
    p_full = full_parameters(true_arm)
    p_base = base.matrix() @ p_full
    for _ in range(10):
        q, v, a = rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6), rng.normal(size=6)
        y = identification_regressor(arm_dynamics, q, v, a)
        # tau = Y P = W_min P_base (Eq. 31 -> 32), and both equal the true model's RNEA plus friction.
        expected = true_arm.inverse_dynamics(q, v, a) + true_arm.friction(v)
        np.testing.assert_allclose(y @ p_full, expected, atol=1e-9)
        np.testing.assert_allclose(base.reduce(y[None, :][0]) @ p_base, expected, atol=1e-8)


def test_rigid_body_base_set_is_table_1s_and_as_large_as_the_link_columns_rank(arm_dynamics, base, rng) -> None:
    # The reference: the rank of the regressor's columns by SVD, link columns alone and all of them.
    q, v, a = rng.uniform(-np.pi, np.pi, (150, 6)), rng.normal(0, 2, (150, 6)), rng.normal(0, 5, (150, 6))
    y = stacked_regressor(arm_dynamics, q, v, a)

    def rank(columns):
        nonzero = columns[:, np.linalg.norm(columns, axis=0) > 1e-9]
        return np.linalg.matrix_rank(nonzero / np.linalg.norm(nonzero, axis=0), tol=1e-8)
    assert (base.independent < 60).sum() == 36 == rank(y[:, :60])
    assert base.rank == rank(y)
    # ZZ alone for link 1 (Table 1 also prints an M_x for it, which a level platform cannot identify:
    # docs/paper-mapping.md §4.1 item 6), then Table 1's XX, XY, XZ, YZ, ZZ, MX, MY for links 2-6 (Eq. 30's set).
    names = base.names(JOINTS)
    expected = ["I_zz_1"] + [f"{p}_{link}" for link in range(2, 7) for p in TABLE_1]
    assert sorted(n for n in names if n[:2] in ("I_", "mc")) == sorted(expected)
    # Rotor inertias 1 and 2 only add to columns the links already have (lumped); the others and all friction stay.
    assert [n for n in names if n.startswith("Ia")] == ["Ia_3", "Ia_4", "Ia_5", "Ia_6"]
    assert sum(n.startswith(("Fv", "Fc")) for n in names) == 12


def periodic_run(true_arm, traj, periods, rng, offset, noise, start=1.3, dt=0.01):
    """A synthetic run: at rest for ``start`` s, then ``periods`` periods, torques of ``true_arm`` plus ``offset``
    and white noise."""
    t = np.arange(0.0, start + periods * traj.period + 1.0, dt)
    q, v, a = traj.sample(np.clip(t - start, 0.0, periods * traj.period))
    tau = np.array([true_arm.inverse_dynamics(*x) + true_arm.friction(x[1]) for x in zip(q, v, a, strict=True)])
    return t, q, tau + offset + rng.normal(0.0, noise, tau.shape)


def test_whole_periods_recover_the_truth_within_the_reported_uncertainty(arm_dynamics, true_arm, base, rng) -> None:
    traj = random_excitation(rng)
    offset = np.array([0.7, 0.0, 0.0, 0.0, -0.15, 0.1])
    t, q, tau = periodic_run(true_arm, traj, 5, rng, offset, noise=0.05)
    assert locate_excitation(t, q, traj) == pytest.approx(1.3, abs=0.01)
    result = identify(t, q, tau, arm_dynamics, excitation=traj, held_out=1, max_condition=1e9)
    assert result.periods == (4, 1) and result.dropped_periods == 0
    truth = base.matrix() @ full_parameters(true_arm)
    estimate, std = result.wls.parameters[:base.rank], result.wls.std[:base.rank]
    assert np.mean(np.abs(estimate - truth) < 3 * std) > 0.95        # the standard deviations are honest
    value, value_std = result.offsets
    identified = result.offset_identified
    assert identified[0] and identified[5]                             # no gravity to hide them
    np.testing.assert_allclose(value[identified], offset[identified], atol=4 * np.nanmax(value_std))
    assert np.all(result.nmse_test < 0.01)
    # A gap in the recording (the run stalled) drops that period, and only that one.
    keep = (t < 1.3 + 2 * traj.period + 2.0) | (t > 1.3 + 2 * traj.period + 2.5)
    gapped = identify(t[keep], q[keep], tau[keep], arm_dynamics, excitation=traj, held_out=1, max_condition=1e9)
    assert gapped.periods == (3, 1) and gapped.dropped_periods == 1


def test_the_first_period_is_found_though_tracked_worse_and_one_after_it_spoiled(true_arm, rng) -> None:
    """A controller settling over the first period (its error 4.6 times the later ones' mean square; twice on the
    fake hardware, where the grid decided which side of the old "twice the best" rule it fell) and a hold in the
    second (the arm 0.1 rad off for 1 s): the excitation still starts where it was played, so the third period is
    not the only one left."""
    traj = random_excitation(rng)
    t, q, _ = periodic_run(true_arm, traj, 3, rng, np.zeros(6), noise=0.0)
    inside = (t - 1.3) / traj.period
    error = np.where(inside < 1.0, 0.03, 0.014)[:, None] * np.sin(2 * np.pi * t[:, None] / 0.5 + np.arange(6))
    error[(inside > 1.4) & (inside < 1.4 + 1.0 / traj.period)] += 0.1
    assert locate_excitation(t, q + error, traj) == pytest.approx(1.3, abs=0.01)


def test_a_period_whose_torque_left_the_others_is_dropped(arm_dynamics, true_arm, rng) -> None:
    """The drives idle on their brakes for 0.3 s in the third of four periods (a stale-state brake): the arm hardly
    moves off the excitation, but the effort drops to zero where gravity is held; that period, and only it, goes."""
    traj = random_excitation(rng)
    t, q, tau = periodic_run(true_arm, traj, 4, rng, np.zeros(6), noise=0.05)
    braked = (t > 1.3 + 2.4 * traj.period) & (t < 1.3 + 2.4 * traj.period + 0.3)
    assert np.abs(tau[braked]).max() > 10.0, "the brake must hide a torque (gravity)"
    tau[braked] = 0.0
    result = identify(t, q, tau, arm_dynamics, excitation=traj, held_out=1, max_condition=1e9)
    assert result.periods == (2, 1) and result.dropped_periods == 1
    assert np.all(result.nmse_test < 0.01)


def test_too_few_whole_periods_refused_with_the_reason(arm_dynamics, true_arm, rng) -> None:
    traj = random_excitation(rng)
    t, q, tau = periodic_run(true_arm, traj, 2, rng, np.zeros(6), noise=0.01)
    with pytest.raises(IdentificationError, match="need at least 3"):
        identify(t, q, tau, arm_dynamics, excitation=traj, held_out=2)


def test_least_squares_recovers_the_base_parameters(arm_dynamics, true_arm, base, rng) -> None:
    traj = random_excitation(rng)
    q, v, a = traj.sample(np.arange(0, traj.period, 0.02))
    tau = np.array([true_arm.inverse_dynamics(*x) + true_arm.friction(x[1]) for x in zip(q, v, a, strict=True)])
    w = base.reduce(stacked_regressor(arm_dynamics, q, v, a))
    truth = base.matrix() @ full_parameters(true_arm)
    exact = least_squares(w, tau, 6, weighted=False)
    np.testing.assert_allclose(exact.parameters, truth, rtol=1e-6, atol=1e-8)
    noise = 0.05
    noisy = least_squares(w, tau + rng.normal(0, noise, tau.shape), 6)
    # Well excited: the noise predicts a relative standard deviation under 1 % (sigma^2 (W^T W)^-1).
    std = noise * np.sqrt(np.diag(np.linalg.inv(w.T @ w)))
    well = std < 0.01 * np.abs(truth)
    assert well.sum() >= 4
    assert np.all(np.abs(noisy.parameters - truth)[well] / np.abs(truth[well]) < 0.05)
    # Every parameter, well excited or not, lies within 5 predicted standard deviations of the truth.
    assert np.all(np.abs(noisy.parameters - truth) < 5 * std + 1e-9)
    assert np.all(nmse(tau, (w @ noisy.parameters).reshape(-1, 6)) < 1e-2)
    # A full parameter set with these base values gives the same torques through ArmDynamics (the feed-forward).
    full = consistent_full_parameters(base, exact.parameters, full_parameters(arm_dynamics))
    loaded = arm_dynamics.with_parameters(full[:66], full[66:72], full[72:])
    np.testing.assert_allclose(loaded.inverse_dynamics(q[5], v[5], a[5]) + loaded.friction(v[5]), tau[5], atol=1e-6)


def test_optimised_excitation_is_better_conditioned_than_random(arm_dynamics, base, rng) -> None:
    grid = np.linspace(0, 10, 40)

    def cond(traj):
        return np.linalg.cond(base.reduce(stacked_regressor(arm_dynamics, *traj.sample(grid))))

    optimised, c = optimise_excitation(cond, 6, HOME, POS, VEL, ACC, candidates=10, iterations=60)
    assert optimised.limit_violation(np.abs(HOME) + POS, VEL, ACC) == 0.0
    random = [cond(random_excitation(rng)) for _ in range(5)]
    assert c < np.median(random)


def test_nmse_is_one_for_a_zero_prediction() -> None:
    tau = np.array([[1.0, -2.0], [3.0, 0.5]])
    np.testing.assert_allclose(nmse(tau, np.zeros_like(tau)), [1.0, 1.0])
    np.testing.assert_allclose(nmse(tau, tau), [0.0, 0.0])


def test_payload_parameters_match_pinocchio_with_the_body_appended(robot_model, arm_dynamics, rng) -> None:
    # Independent reference: the payload appended as a body, its torque = RNEA(with) - RNEA(without).
    mass, com = 2.0, np.array([0.08, -0.03, 0.05])
    model = robot_model.arm.copy()
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    model.appendBodyToJoint(flange.parentJoint, pin.Inertia(mass, flange.placement.act(com), np.zeros((3, 3))),
                            pin.SE3.Identity())
    loaded = ArmDynamics(model)
    delta = payload_parameter_change(arm_dynamics, mass, com)
    for _ in range(5):
        q, v, a = rng.uniform(-2, 2, 6), rng.normal(0, 1, 6), rng.normal(0, 3, 6)
        expected = loaded.inverse_dynamics(q, v, a) - arm_dynamics.inverse_dynamics(q, v, a)
        np.testing.assert_allclose(identification_regressor(arm_dynamics, q, v, a) @ delta, expected, atol=1e-9)


def test_eq38_gains_and_offsets_recovered_exactly_from_noise_free_runs(arm_dynamics, true_arm, base, rng) -> None:
    k, b = np.array([10.4, 11.5, 11.2, 3.5, 4.0, 3.7]), np.array([0.5, -0.6, 0.3, 0.1, -0.15, 0.1])
    theta = base.matrix() @ full_parameters(true_arm)
    delta = payload_parameter_change(arm_dynamics, 2.0, [0.08, 0.0, 0.05])
    runs = []
    for _ in range(2):
        q, v, a = rng.uniform(-2, 2, (300, 6)), rng.normal(0, 1, (300, 6)), rng.normal(0, 3, (300, 6))
        runs.append(stacked_regressor(arm_dynamics, q, v, a))
    payload = (runs[1] @ delta).reshape(-1, 6)
    w_a, w_b = base.reduce(runs[0]), base.reduce(runs[1])
    current_a = ((w_a @ theta).reshape(-1, 6) - b) / k
    current_b = ((w_b @ theta).reshape(-1, 6) + payload - b) / k
    cal = calibrate_drives(w_a, current_a, w_b, current_b, payload)
    np.testing.assert_allclose(cal.torque_constant, k, rtol=1e-6)
    np.testing.assert_allclose(cal.torque_offset, b, atol=1e-6)
    np.testing.assert_allclose(cal.base_parameters, theta, rtol=1e-5, atol=1e-8)
    assert np.all(cal.reliable(0.001))
