"""Hybrid / SMC / PID: feed-forward against Eq. 8, identified-model round trip, closed-loop tracking."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from mobmanip_ros.core.controller_settings import ControllerSettings, build_controller, retune
from mobmanip_ros.core.controllers import (
    ActuatorReference,
    ActuatorState,
    HybridController,
    PidController,
    SlidingModeController,
    saturate,
)
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics
from mobmanip_ros.core.errors import ConfigError, NonFiniteInputError
from mobmanip_ros.core.identified_model import load_identified_arm, save_identified_arm
from mobmanip_ros.core.robot_model import FLANGE_FRAME
from mobmanip_ros.core.sliding_mode import SlidingModeGains

Q0 = np.array([0.0, -1.2, 1.0, -1.0, -1.57, 0.0])


@pytest.fixture
def combined(platform_dynamics, arm_dynamics) -> CombinedDynamics:
    return CombinedDynamics(platform_dynamics, arm_dynamics)


def test_hybrid_on_the_reference_is_pure_inverse_dynamics(combined, arm_dynamics, platform_dynamics, rng) -> None:
    q = np.concatenate([rng.normal(size=4), Q0])
    v, a = rng.normal(size=10), rng.normal(size=10)
    out = HybridController(combined).compute(ActuatorState(q, v), ActuatorReference(q, v, a), 0.004)
    # e = 0, e_dot = 0: s = 0, the feedback vanishes and tau is Eq. 10 for the wheels and RNEA (Eq. 8) for the arm.
    np.testing.assert_allclose(out.feedback, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.torque[4:], arm_dynamics.inverse_dynamics(Q0, v[4:], a[4:]), atol=1e-9)
    np.testing.assert_allclose(out.torque[:4], platform_dynamics.inverse_dynamics(v[:4], a[:4]), atol=1e-12)


def test_identified_file_round_trip_reproduces_the_true_arm(tmp_path, robot_model, robot_config, arm_dynamics,
                                                            rng) -> None:
    # The "true" arm: a 1.5 kg payload at the flange. Its parameters, written and read back, give its RNEA.
    true_model = robot_model.arm.copy()
    flange = true_model.frames[true_model.getFrameId(FLANGE_FRAME)]
    true_model.appendBodyToJoint(flange.parentJoint, pin.Inertia(1.5, flange.placement.act(np.array([0, 0, .05])),
                                                                 np.zeros((3, 3))), pin.SE3.Identity())
    truth = ArmDynamics(true_model, viscous_friction=np.full(6, 0.5), coulomb_friction=np.full(6, 1.0))
    path = tmp_path / "identified.yaml"
    save_identified_arm(path, robot_config.arm.joint_names, truth.inertial_parameters(), truth.viscous_friction,
                        truth.coulomb_friction)
    loaded = load_identified_arm(path, arm_dynamics, robot_config.arm.joint_names)
    q, v, a = Q0, rng.normal(size=6), rng.normal(size=6)
    np.testing.assert_allclose(loaded.inverse_dynamics(q, v, a), truth.inverse_dynamics(q, v, a), atol=1e-9)
    np.testing.assert_allclose(loaded.friction(v), truth.friction(v))
    path.write_text("format: something_else\n")
    with pytest.raises(ConfigError, match="not an identified-arm file"):
        load_identified_arm(path, arm_dynamics, robot_config.arm.joint_names)


def track(controller, arm: ArmDynamics, t_end: float = 3.0, dt: float = 0.004):
    """Closed loop on the arm alone (exact nominal plant) following a sinusoid.

    Returns the RMS position error (rad) and RMS feedback and feed-forward torques (N m) after the first second.
    """
    q, v = Q0.copy(), np.zeros(6)
    errors, feedback, feedforward = [], [], []
    for k in range(int(t_end / dt)):
        t = k * dt
        qd = Q0 + 0.3 * np.sin(1.5 * t) * np.array([1, 1, 1, 1, 1, 1])
        vd = 0.45 * np.cos(1.5 * t) * np.ones(6)
        ad = -0.675 * np.sin(1.5 * t) * np.ones(6)
        state = ActuatorState(np.concatenate([np.zeros(4), q]), np.concatenate([np.zeros(4), v]))
        ref = ActuatorReference(np.concatenate([np.zeros(4), qd]), np.concatenate([np.zeros(4), vd]),
                                np.concatenate([np.zeros(4), ad]))
        out = controller.compute(state, ref, dt)
        tau = out.torque[4:]
        for _ in range(4):
            acc = arm.forward_dynamics(q, v, tau)
            v = v + acc * dt / 4
            q = q + v * dt / 4
        if t > 1.0:
            errors.append(q - qd)
            feedback.append(out.feedback[4:])
            feedforward.append(out.feedforward[4:])
    rms = [float(np.sqrt(np.mean(np.square(x)))) for x in (errors, feedback, feedforward)]
    return tuple(rms)


def test_on_an_exact_plant_the_feedforward_carries_the_motion(combined, arm_dynamics) -> None:
    gains = SlidingModeGains()
    hybrid, hybrid_fb, hybrid_ff = track(HybridController(combined, gains), arm_dynamics)
    smc, smc_fb, smc_ff = track(SlidingModeController(np.diag(combined.mass_matrix(Q0)), gains), arm_dynamics)
    kp = np.array([0, 0, 0, 0, 400.0, 400.0, 300.0, 60.0, 60.0, 30.0])
    pid, _, _ = track(PidController(kp, kp * 2, kp / 15, np.full(10, 50.0)), arm_dynamics)
    assert hybrid < 2e-3 and smc < 5e-3 and hybrid < pid / 3, (hybrid, smc, pid)
    # The sliding-mode feedback of the hybrid law only mops up the sampling error; plain SMC's does all the work.
    assert hybrid_fb < 0.1 * hybrid_ff, (hybrid_fb, hybrid_ff)
    assert smc_ff == 0.0 and smc_fb > 5 * hybrid_fb, (smc_fb, hybrid_fb)


def test_pid_signs_and_anti_windup() -> None:
    pid = PidController(np.full(10, 2.0), np.full(10, 1.0), np.full(10, 0.5), np.full(10, 3.0))
    state = ActuatorState(np.ones(10), np.zeros(10))
    ref = ActuatorReference(np.zeros(10), np.zeros(10), np.zeros(10))
    first = pid.compute(state, ref, 0.1).torque
    assert np.all(first < 0)                                  # above the reference: push back
    for _ in range(1000):
        out = pid.compute(state, ref, 0.1)
    np.testing.assert_allclose(out.torque, -2.0 - 3.0)        # P term plus the clamped integral
    pid.reset()
    np.testing.assert_allclose(pid.compute(state, ref, 0.1).torque, first)


def test_the_pid_derivative_filter_is_a_first_order_lag_and_restarts_on_resume() -> None:
    """K_d only, a step of e_dot from 0 to -1 rad/s: the torque follows 1 - exp(-n dt / tau) of K_d per unit rate,
    the discrete first-order low-pass; unfiltered it steps at once. After ``resume`` the first rate passes
    unfiltered (the filter does not start from a rate measured before a hold)."""
    tau, dt, kd = 0.01, 0.004, 3.0
    pid = PidController(np.zeros(10), np.zeros(10), np.full(10, kd), np.zeros(10), derivative_filter=tau)
    rest = ActuatorReference(np.zeros(10), np.zeros(10), np.zeros(10))
    pid.compute(ActuatorState(np.zeros(10), np.zeros(10)), rest, dt)
    moving = ActuatorState(np.zeros(10), np.ones(10))           # e_dot = q_dot - q_dot_d = +1: pushed back
    got = [pid.compute(moving, rest, dt).torque[0] for _ in range(5)]
    expected = [-kd * (1 - np.exp(-n * dt / tau)) for n in range(1, 6)]
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    pid.resume()
    np.testing.assert_allclose(pid.compute(moving, rest, dt).torque, -kd)
    unfiltered = PidController(np.zeros(10), np.zeros(10), np.full(10, kd), np.zeros(10))
    unfiltered.compute(ActuatorState(np.zeros(10), np.zeros(10)), rest, dt)
    np.testing.assert_allclose(unfiltered.compute(moving, rest, dt).torque, -kd)


def test_the_pid_with_feedforward_is_inverse_dynamics_on_the_reference_and_tracks_better(combined, arm_dynamics,
                                                                                          platform_dynamics,
                                                                                          rng) -> None:
    """§5's PID + feed-forward: on the reference (e = 0) its torque is RNEA for the arm and Eq. 10 for the wheels,
    as the hybrid law's is; on an exact plant the model does the work the plain PID's gains must."""
    from mobmanip_ros.core.controllers import ModelFeedforward
    q = np.concatenate([rng.normal(size=4), Q0])
    v, a = rng.normal(size=10), rng.normal(size=10)
    kp = np.array([0, 0, 0, 0, 400.0, 400.0, 300.0, 60.0, 60.0, 30.0])
    with_model = PidController(kp, kp * 2, kp / 15, np.full(10, 50.0), feedforward=ModelFeedforward(combined))
    out = with_model.compute(ActuatorState(q, v), ActuatorReference(q, v, a), 0.004)
    np.testing.assert_allclose(out.feedback, 0.0, atol=1e-12)
    np.testing.assert_allclose(out.torque[4:], arm_dynamics.inverse_dynamics(Q0, v[4:], a[4:]), atol=1e-9)
    np.testing.assert_allclose(out.torque[:4], platform_dynamics.inverse_dynamics(v[:4], a[:4]), atol=1e-12)
    plain, _, _ = track(PidController(kp, kp * 2, kp / 15, np.full(10, 50.0)), arm_dynamics)
    fed, fed_fb, fed_ff = track(PidController(kp, kp * 2, kp / 15, np.full(10, 50.0),
                                              feedforward=ModelFeedforward(combined)), arm_dynamics)
    assert fed < plain / 3 and fed_fb < 0.1 * fed_ff, (fed, plain, fed_fb, fed_ff)


def test_saturate_and_non_finite(combined) -> None:
    clipped, n = saturate(np.array([5.0, -7.0, 1.0]), np.array([6.0, 6.0, 0.5]))
    np.testing.assert_allclose(clipped, [5.0, -6.0, 0.5])
    assert n == 2
    bad = ActuatorState(np.full(10, np.nan), np.zeros(10))
    with pytest.raises(NonFiniteInputError):
        HybridController(combined).compute(bad, ActuatorReference(np.zeros(10), np.zeros(10), np.zeros(10)), 0.004)


@pytest.mark.parametrize("culprit", ["measured position", "measured velocity", "reference position",
                                     "reference velocity", "reference acceleration"])
@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test_each_non_finite_input_is_named(combined, culprit, value) -> None:
    vectors = {name: np.zeros(10) for name in ("measured position", "measured velocity", "reference position",
                                               "reference velocity", "reference acceleration")}
    vectors[culprit][3] = value
    state = ActuatorState(vectors["measured position"], vectors["measured velocity"])
    ref = ActuatorReference(vectors["reference position"], vectors["reference velocity"],
                            vectors["reference acceleration"])
    with pytest.raises(NonFiniteInputError, match=culprit):
        HybridController(combined).compute(state, ref, 0.004)
    laws = (SlidingModeController(np.ones(10)), PidController(*np.ones((4, 10))))
    for law in laws if culprit != "reference acceleration" else ():     # only the feed-forward reads it
        with pytest.raises(NonFiniteInputError, match=culprit):
            law.compute(state, ref, 0.004)


@pytest.mark.filterwarnings("ignore:overflow encountered in matmul:RuntimeWarning")
def test_finite_inputs_whose_products_overflow_are_not_refused() -> None:
    # The single finiteness check squares errors and rates: an overflow there (1e160^2) is no bad input.
    q = np.concatenate([np.full(4, 1e160), np.zeros(6)])
    out = SlidingModeController(np.ones(10)).compute(ActuatorState(q, np.full(10, 1e160)),
                                                     ActuatorReference(np.zeros(10), np.zeros(10), np.zeros(10)),
                                                     0.004)
    assert np.isfinite(out.feedback).all()


def test_controller_settings_round_trip_through_node_parameters() -> None:
    from mobmanip_ros.core.controller_settings import ControllerSettings, PidGains
    from mobmanip_ros.core.sliding_mode import SlidingModeGains
    settings = ControllerSettings("smc", SlidingModeGains(alpha=7.0, kp=12.0),
                                  replace(PidGains().scaled(2.0, 0.5, 1.5), derivative_filter=0.01),
                                  pid_feedforward=True)
    params = settings.to_parameters()
    assert params["smc.alpha"] == 7.0 and params["pid.kp"][4] == 1200.0 and params["law"] == "smc"
    assert ControllerSettings.from_parameters(params) == settings
    assert ControllerSettings.from_parameters({"law": "pid"}) == ControllerSettings("pid")
    with pytest.raises(ValueError, match="law"):
        ControllerSettings.from_parameters({"law": "lqr"})
    # Every name is one the node declares, and a params file's nested groups are the same names.
    from mobmanip_ros.nodes.hybrid_controller import SPECS
    from mobmanip_ros.ros.parameters import flattened, nested
    assert set(params) <= {spec.name for spec in SPECS}
    assert flattened(nested(params)) == params and nested(params)["smc"]["kp"] == 12.0


def test_a_pid_retuned_mid_run_keeps_the_torque_its_integral_holds() -> None:
    """Bumpless: at the error the integral has built up against, K_i and K_p change; the integral torque is
    what it was (clamped to a new, lower limit), so only the retuned P term moves the output."""
    pid = PidController(np.full(10, 2.0), np.full(10, 1.0), np.full(10, 0.5), np.full(10, 3.0))
    state = ActuatorState(np.full(10, 0.1), np.zeros(10))
    ref = ActuatorReference(np.zeros(10), np.zeros(10), np.zeros(10))
    for _ in range(20):
        before = pid.compute(state, ref, 0.1).torque          # integral -0.2 rad s -> -0.2 N m held
    pid.retune(np.full(10, 4.0), np.full(10, 8.0), np.full(10, 0.5), np.full(10, 3.0))
    after = pid.compute(ActuatorState(np.zeros(10), np.zeros(10)), ref, 0.0).torque
    np.testing.assert_allclose(after, before + 2.0 * 0.1)     # the P term gone at zero error: the held -0.2 N m
    pid.retune(np.full(10, 4.0), np.full(10, 8.0), np.full(10, 0.5), np.full(10, 0.1))
    np.testing.assert_allclose(pid.compute(ActuatorState(np.zeros(10), np.zeros(10)), ref, 0.0).torque, -0.1)


def test_retune_swaps_the_sliding_gains_and_refuses_another_law(combined, robot_config) -> None:
    settings = ControllerSettings()
    controller = build_controller(settings, combined, robot_config)
    softer = replace(settings, sliding=replace(settings.sliding, k0=10.0, kp=12.0))
    retune(controller, softer)
    assert controller.gains == softer.sliding
    with pytest.raises(ValueError, match="cannot retune"):
        retune(controller, replace(settings, mode="pid"))


def test_a_retune_that_would_drop_a_held_integral_torque_is_refused_and_changes_nothing() -> None:
    pid = PidController(np.full(10, 2.0), np.full(10, 1.0), np.full(10, 0.5), np.full(10, 3.0))
    state = ActuatorState(np.full(10, 0.1), np.zeros(10))
    ref = ActuatorReference(np.zeros(10), np.zeros(10), np.zeros(10))
    for _ in range(20):
        before = pid.compute(state, ref, 0.1).torque
    ki = np.full(10, 1.0)
    ki[4] = 0.0
    with pytest.raises(ValueError, match=r"K_i 0 on actuator\(s\) \[4\]"):
        pid.retune(np.full(10, 2.0), ki, np.full(10, 0.5), np.full(10, 3.0))
    np.testing.assert_allclose(pid.compute(state, ref, 0.0).torque, before)


def test_a_shifted_reference_is_the_constant_acceleration_motion_at_the_other_instant() -> None:
    # q(t) = q0 + v0 t + a t^2 / 2 sampled at t = 0.004, shifted to t = 0.004 + tau, against q(t + tau) itself.
    q0, v0, a = np.linspace(-1.0, 1.0, 10), np.linspace(2.0, -3.0, 10), np.linspace(0.5, -4.0, 10)

    def at(t: float) -> ActuatorReference:
        return ActuatorReference(q0 + v0 * t + 0.5 * a * t * t, v0 + a * t, a)

    for tau in (0.004, -0.004, 0.05):
        shifted, exact = at(0.004).shifted(tau), at(0.004 + tau)
        np.testing.assert_allclose(shifted.position, exact.position, atol=1e-12)
        np.testing.assert_allclose(shifted.velocity, exact.velocity, atol=1e-12)
    per_actuator = at(0.004).shifted(np.repeat([0.004, -0.004], (4, 6)))       # wheels and arm each to its own
    np.testing.assert_allclose(per_actuator.position[:4], at(0.008).position[:4], atol=1e-12)
    np.testing.assert_allclose(per_actuator.position[4:], at(0.0).position[4:], atol=1e-12)


def test_the_filtered_law_lags_a_rate_step_and_resume_restarts_it_keeping_the_integral(combined, robot_config) -> None:
    """A step in the measured rate reaches the filtered law only partly, as the first-order lag's first sample
    (1 - exp(-dt/tau)) of it, against the unfiltered law; after ``resume`` (a hold) the law acts on the measured
    rate at once, as an unfiltered law holding the same integral does."""
    dt, tau = 0.004, 0.02

    def pair(integral_gain: float) -> tuple:
        sliding = replace(SlidingModeGains(), integral_gain=integral_gain, error_rate_filter=tau)
        return tuple(build_controller(ControllerSettings(sliding=replace(sliding, error_rate_filter=f)), combined,
                                      robot_config) for f in (tau, 0.0))

    q = np.concatenate([np.zeros(4), Q0])
    reference = ActuatorReference(q, np.zeros(10), np.zeros(10))
    still = ActuatorState(q + 1e-4, np.zeros(10))       # inside the layer and |e| < epsilon: the law is linear in
    rate = np.zeros(10)                                 # the rate, so its change is proportional to the rate's
    rate[5] = 0.01
    moving = ActuatorState(q + 1e-4, rate)
    filtered, plain = pair(0.0)
    for law in (filtered, plain):
        for _ in range(20):
            before = law.compute(still, reference, dt).feedback
    change_plain = plain.compute(moving, reference, dt).feedback - before
    change_filtered = filtered.compute(moving, reference, dt).feedback - before
    assert np.abs(change_plain).max() > 1e-3
    np.testing.assert_allclose(change_filtered, (1 - np.exp(-dt / tau)) * change_plain, rtol=1e-9, atol=1e-12)

    filtered, plain = pair(300.0)
    for law in (filtered, plain):
        for _ in range(50):
            law.compute(still, reference, dt)            # the integral builds up on a standing error
    np.testing.assert_allclose(filtered.integral.sigma, plain.integral.sigma, rtol=1e-12)
    assert np.abs(filtered.integral.sigma).max() > 0
    for _ in range(5):
        filtered.compute(ActuatorState(q + 1e-4, -rate), reference, dt)    # its filter now remembers a rate ...
    filtered.integral.sigma = plain.integral.sigma.copy()
    filtered.resume()                                                      # ... that a hold made stale
    np.testing.assert_allclose(filtered.compute(moving, reference, dt).feedback,
                               plain.compute(moving, reference, dt).feedback, rtol=1e-12)
    np.testing.assert_allclose(filtered.integral.sigma, plain.integral.sigma, rtol=1e-12)


def test_switching_the_rate_filter_off_is_refused_while_the_law_runs_and_taken_once_it_is_reset(combined,
                                                                                               robot_config) -> None:
    """Off, the law would act on the raw rate at once: a step of its rate gain times the noise the filter held
    back. Lowering it keeps the filter's state, so that is taken; off is taken once the law is reset (inactive)."""
    on = ControllerSettings(sliding=replace(SlidingModeGains(), error_rate_filter=0.02))
    controller = build_controller(on, combined, robot_config)
    q = np.concatenate([np.zeros(4), Q0])
    controller.compute(ActuatorState(q, np.full(10, 0.01)), ActuatorReference(q, np.zeros(10), np.zeros(10)), 0.004)
    off = replace(on, sliding=replace(on.sliding, error_rate_filter=0.0))
    with pytest.raises(ValueError, match="error_rate_filter 0 while the law runs"):
        retune(controller, off)
    assert controller.gains.error_rate_filter == 0.02
    retune(controller, replace(on, sliding=replace(on.sliding, error_rate_filter=0.005)))
    controller.reset()
    retune(controller, off)
    assert controller.gains.error_rate_filter == 0.0
