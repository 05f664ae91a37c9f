"""The simulated plant against first principles: energy, Newton, slip, brakes."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.sim.disturbances import SlipSchedule
from mobmanip_ros.sim.plant import MobileManipulatorPlant, PlantParameters

Q0 = np.array([0.0, -1.2, 1.0, -1.0, -1.57, 0.0])


def frictionless(robot_config) -> MobileManipulatorPlant:
    params = PlantParameters(wheel_viscous_friction=np.zeros(4), rolling_resistance_coefficient=0.0)
    return MobileManipulatorPlant(robot_config, params, np.zeros(3), Q0, max_step=2e-4)


def test_energy_conserved_without_friction(robot_config) -> None:
    plant = frictionless(robot_config)
    plant.state.wheel_rate = plant.mecanum.wheel_rates([0.3, -0.1, 0.4])
    plant.state.q_dot = np.array([0.3, -0.2, 0.4, 0.1, -0.3, 0.2])
    e0 = plant.energy()
    plant.step(np.zeros(10), 0.5)
    assert plant.energy() == pytest.approx(e0, abs=2e-3 * abs(e0) + 0.05)


def test_straight_drive_obeys_newton(robot_config) -> None:
    plant = frictionless(robot_config)
    torque = 0.5
    plant.step(np.concatenate([np.full(4, torque), np.zeros(6)]), 0.2, braked=np.ones(6, bool))
    p = robot_config.platform
    mass = p.mass + robot_config.arm.mass.sum()
    # 4 T / R drives the whole mass plus the four wheels' spin inertia (energy: 4 T w = d/dt 1/2 (m + 4 J/R^2) v^2).
    expected = 4 * torque / p.wheel_radius / (mass + 4 * p.wheel_inertia / p.wheel_radius**2) * 0.2
    assert plant.body_twist()[0] == pytest.approx(expected, rel=0.01)
    # Table 2 puts the platform centre of mass 3 cm off the centre line: a small sideways drift, nothing more.
    assert abs(plant.state.base_pose[1]) < 0.01 * plant.state.base_pose[0]


def test_slip_scales_the_platform_motion(robot_config) -> None:
    plant = frictionless(robot_config)
    rates = plant.mecanum.wheel_rates([0.5, 0.0, 0.0])
    plant.state.wheel_rate = rates.copy()
    plant.step(np.zeros(10), 0.01, slip=np.full(4, 0.8), braked=np.ones(6, bool))
    # Eq. 15-16: the platform moves at 0.2 of what its wheels roll.
    assert plant.state.base_pose[0] == pytest.approx(0.2 * 0.5 * 0.01, rel=0.02)


def test_brakes_hold_the_arm_against_gravity(robot_config) -> None:
    plant = MobileManipulatorPlant(robot_config, PlantParameters(payload_mass=1.5), np.zeros(3), Q0)
    plant.step(np.zeros(10), 0.5, braked=np.ones(6, bool))
    np.testing.assert_allclose(plant.state.q, Q0)
    plant.step(np.zeros(10), 0.2)
    assert np.linalg.norm(plant.state.q - Q0) > 0.01            # released, it falls


def test_slip_schedule_paper_windows() -> None:
    s = SlipSchedule(np.full(4, 0.8), [50.0, 100.0, 200.0, 250.0])
    assert not s.active(49.9) and s.active(50.0) and s.active(99.9) and not s.active(100.0) and s.active(220.0)
    np.testing.assert_allclose(s.at(75.0), 0.8)
    with pytest.raises(ValueError, match="pairs"):
        SlipSchedule(np.zeros(4), [1.0])


def test_tcp_position_is_the_tcp_poses_translation(robot_config) -> None:
    plant = MobileManipulatorPlant(robot_config, PlantParameters(payload_mass=1.5), np.array([0.3, -0.2, 2.0]), Q0)
    plant.state.q = Q0 + 0.3
    assert plant.tcp_position().tolist() == plant.tcp_pose().translation.tolist()
