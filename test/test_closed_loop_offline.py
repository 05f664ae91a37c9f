"""The control loop without ROS: the paper's gains need a short loop latency (what config/sim.yaml relies on)."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import yaml

from mobmanip_ros.control.stack import StackOptions, build_control_stack
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.sliding_mode import SlidingModeGains
from mobmanip_ros.experiments.configuration import deployed_planner
from mobmanip_ros.resources import config_file
from mobmanip_ros.sim.closed_loop import OfflineLoop, fake_hardware_plant

FAR_GOAL = np.array([2.29, 0.13, 0.74])     # 1.5 m ahead of the start TCP
SIM_GAINS = SlidingModeGains(alpha=8.0, beta=8.0, k0=15.0, kp=15.0, boundary_layer=1.0, epsilon=0.01)


def far_run(robot_config, gains, rate, delay):
    stack = build_control_stack(robot_config, ControllerSettings("hybrid", gains), StackOptions(rate=rate))
    loop = OfflineLoop(robot_config, stack, fake_hardware_plant(), delay=delay)
    log = loop.run([FAR_GOAL], duration_per_goal=20.0).arrays()
    settled = log["time"] > log["time"][-1] - 1.0
    return log, np.abs(log["joint_error"][log["time"] > 1.0][:, 4:]).max(), \
        np.linalg.norm(log["tcp_true"][settled] - FAR_GOAL, axis=1).max()


def test_paper_gains_track_tightly_with_a_short_loop(robot_config) -> None:
    log, joint_error, tcp_error = far_run(robot_config, SlidingModeGains(), rate=250.0, delay=0.002)
    assert log["state"][-1] == "reached"
    assert tcp_error < 0.005 and joint_error < 0.02, (tcp_error, joint_error)
    assert np.linalg.norm(log["base_true"][-1][:2]) > 1.0


def test_paper_gains_degrade_at_the_single_process_latency_and_sim_gains_do_not(robot_config) -> None:
    # 100 Hz with 10 ms feedback-to-torque latency: what the one-process sim measures (docs/performance.md).
    _, paper_joint, _ = far_run(robot_config, SlidingModeGains(boundary_layer=1.0, epsilon=0.01), 100.0, 0.010)
    log, sim_joint, sim_tcp = far_run(robot_config, SIM_GAINS, 100.0, 0.010)
    assert log["state"][-1] == "reached" and sim_tcp < 0.005
    assert sim_joint < paper_joint, (sim_joint, paper_joint)


HOLD_POSTURE = np.array([-0.5, -1.9, 2.0, -0.4, 1.2, -0.7])   # issue 11's start posture


def hold_error(robot_config, settings: ControllerSettings, rate: float, delay: float) -> np.ndarray:
    """Per arm joint, the largest |q - q_ref| after 2 s of holding HOLD_POSTURE under the fake's payload."""
    stack = build_control_stack(robot_config, settings, StackOptions(rate=rate))
    loop = OfflineLoop(robot_config, stack, fake_hardware_plant(), delay=delay)
    loop.plant.state.q[:] = HOLD_POSTURE
    reference = ActuatorReference(np.concatenate([np.zeros(4), HOLD_POSTURE]), np.zeros(10), np.zeros(10))
    times, positions, _ = loop.track(lambda t: reference, 3.0)
    return np.abs(positions[times > 2.0] - HOLD_POSTURE).max(axis=0)


def shipped(name: str) -> ControllerSettings:
    """The hybrid controller's feedback inertia and sliding-mode gains as the package's config ``name`` gives them
    (each file sets every one that differs from the paper's; the rest are the core's defaults)."""
    section = yaml.safe_load(config_file(name).read_text())["/**/hybrid_controller"]["ros__parameters"]
    return ControllerSettings.from_parameters({"feedback_inertia": section["feedback_inertia"],
                                               **{f"smc.{key}": value for key, value in section["smc"].items()}})


@pytest.mark.parametrize(("config", "rate", "delay"), [("hybrid_controller.yaml", 250.0, 0.002),
                                                       ("sim.yaml", 100.0, 0.010)])
def test_the_shipped_gains_hold_the_payload_within_1_mrad_and_need_the_surface_integral(
        robot_config, config, rate, delay) -> None:
    settings = shipped(config)
    assert settings.sliding.integral_gain > 0
    with_integral = hold_error(robot_config, settings, rate, delay)
    without = hold_error(robot_config, replace(settings, sliding=replace(settings.sliding, integral_gain=0.0)),
                         rate, delay)
    assert with_integral.max() < 1e-3, with_integral
    assert without.max() > 2e-3, without          # 4.4 mrad (250 Hz) and 43 mrad (100 Hz) on wrist_1


@pytest.mark.parametrize(("config", "rate", "delay"), [("hybrid_controller.yaml", 250.0, 0.004),
                                                       ("sim.yaml", 100.0, 0.010)])
def test_the_shipped_gains_need_the_coupled_inertia_at_their_latency(robot_config, config, rate, delay) -> None:
    """A whole period of latency at 250 Hz, the one-process composition's 10 ms at 100 Hz: with Eq. 11's
    block-diagonal inertia the arm-against-platform modes get up to 2.5x the designed gain and the torque
    chatters; with the coupled one it does not."""
    settings = shipped(config)
    assert settings.feedback_inertia == "coupled"
    variation = {}
    for inertia in ("coupled", "eq11"):
        stack = build_control_stack(robot_config, replace(settings, feedback_inertia=inertia), StackOptions(rate=rate))
        loop = OfflineLoop(robot_config, stack, fake_hardware_plant(), delay=delay)
        log = loop.run([FAR_GOAL], duration_per_goal=20.0).arrays()
        variation[inertia] = np.abs(np.diff(log["torque"], axis=0)).sum() / log["time"][-1]
        if inertia == "coupled":
            assert log["state"][-1] == "reached"
    # Measured (the torque's total variation summed over the actuators): 48 against 36 000 N m/s at 250 Hz, 25
    # against 6 200 at 100 Hz.
    assert variation["coupled"] < 100.0 < 10 * 100.0 < variation["eq11"], variation


@pytest.mark.parametrize("mode, rate, delay", [("pid", 100.0, 0.01), ("smc", 250.0, 0.002)])
def test_the_wheels_do_not_fight_each_other(robot_config, mode, rate, delay) -> None:
    """Per-wheel gains (the PID's, plain SMC's diagonal inertia) set for the platform are ten times too stiff for
    the mode that turns the wheels against each other (only their own inertia resists it). Unscaled, the PID at
    the one-process composition's 100 Hz with 10 ms of latency limit-cycled it at 37 rad/s (the fake's wheels
    reached 87 rad/s in excite under load, and the host rejected their feedback as implausible), and plain SMC
    at the robot's 250 Hz at 7.4 rad/s with 11 N m RMS of wheel torque against wheel torque (6 N m is a
    wheel's limit). Scaled to that mode's inertia, the wheels stay within 1 rad/s of turning together."""
    goal = np.array([1.2, 0.3, 0.7])
    stack = build_control_stack(robot_config, ControllerSettings(mode), StackOptions(rate=rate))
    combined = stack.combined
    loop = OfflineLoop(robot_config, stack, fake_hardware_plant(), delay=delay, wheel_velocity_noise=0.05)
    log = loop.run([goal], 6.0)
    direction = combined.platform.internal_mode().direction
    internal_rate, internal_torque = np.array(log.velocity)[:, :4] @ direction, np.array(log.torque)[:, :4] @ direction
    assert np.abs(internal_rate).max() < 1.0, np.abs(internal_rate).max()      # measured 0.18 (PID), 0.59 (SMC)
    assert np.sqrt(np.mean(internal_torque ** 2)) < 0.5                        # measured 0.01, 0.14 N m
    assert np.linalg.norm(log.tcp_true[-1] - goal) < 0.005      # measured 1.4, 0.7 mm (before: 11.6, 1.4)


def test_the_error_rate_filter_takes_the_hub_speed_noise_out_of_the_arm_torque(robot_config) -> None:
    """The §5 experiments' 0.05 rad/s noise on the measured hub speeds reaches the arm's torque through the
    wheels' stiff loop and the platform; the same law without the noise is the reference for what the path
    itself needs. With a 10 ms filter on the error rate, the noise's share of the variation (over the noise-free
    run's) halves, and the TCP still tracks within 0.4 mm RMS. (The filtered noise's increments are smaller by
    a / sqrt(2 - a) = 0.26, a = 1 - exp(-dt / tau), than white noise's; the closed loop and the platform between
    the wheels and the arm pass on less of that gain.)"""
    from mobmanip_ros.experiments.runner import simulate
    from mobmanip_ros.experiments.scenarios import SCENARIOS, Case, Variant

    scenario = SCENARIOS["comparison"]
    gains = replace(SlidingModeGains(), boundary_layer=5.0, epsilon=0.02)
    index = {}
    for label, noise, tau in (("noise-free", 0.0, 0.0), ("noisy", scenario.hub_speed_noise, 0.0),
                              ("filtered", scenario.hub_speed_noise, 0.01)):
        settings = ControllerSettings("hybrid", replace(gains, error_rate_filter=tau))
        run = simulate(Case(replace(scenario, hub_speed_noise=noise), Variant("hybrid", "hybrid"), 8.0, 1, settings,
                            deployed_planner()),
                       robot_config)
        index[label] = run.metrics["chattering_Nm_per_s"]
        assert run.metrics["rms_tcp_mm"] < 0.4, (label, run.metrics["rms_tcp_mm"])
    # Measured: 3.0 (noise-free), 119 (noisy), 61 (filtered) N m/s.
    assert index["noisy"] > 10 * index["noise-free"], index
    assert index["filtered"] - index["noise-free"] < 0.6 * (index["noisy"] - index["noise-free"]), index
