"""The whole body's actuator-space inertia (core/coupled_inertia.py) against the kinetic energy, and why the
law needs it: Eq. 11's block-diagonal inertia over-states the coupled modes."""
from __future__ import annotations

import numpy as np
import pinocchio as pin

from mobmanip_ros.core.coupled_inertia import CoupledInertia
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics, PlatformDynamics
from mobmanip_ros.core.kinematics import planar_rotation
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_model import build_whole_body_model


def test_its_quadratic_form_is_the_whole_bodys_kinetic_energy_at_any_heading(robot_config, rng) -> None:
    p = robot_config.platform
    mecanum = MecanumKinematics(p.wheel_radius, p.half_wheelbase, p.half_track)
    model = build_whole_body_model(robot_config)
    data = model.createData()
    inertia = CoupledInertia(robot_config)
    for _ in range(20):
        q_arm, u, heading = rng.uniform(-2.5, 2.5, 6), rng.normal(0.0, 2.0, 10), rng.uniform(-np.pi, np.pi)
        # Eq. 16 at this heading: the wheels drive the base's world-frame twist, the joints their own rates.
        v = np.concatenate([planar_rotation(heading) @ mecanum.forward_matrix @ u[:4], u[4:]])
        energy = pin.computeKineticEnergy(model, data, np.concatenate([[0.3, -0.2, heading], q_arm]), v) \
            + 0.5 * p.wheel_inertia * u[:4] @ u[:4]
        m = inertia.matrix_unchecked(q_arm)
        np.testing.assert_allclose(0.5 * u @ m @ u, energy, rtol=1e-10)
        np.testing.assert_allclose(m, m.T, atol=1e-12)


def test_eq11_over_states_the_coupled_modes_by_up_to_2_5(robot_config, robot_model, rng) -> None:
    """The gain a block-diagonal law applies in a mode is its eigenvalue of M_u^-1 M_Eq.11 times the design's."""
    p = robot_config.platform
    eq11 = CombinedDynamics(PlatformDynamics(robot_config, MecanumKinematics(p.wheel_radius, p.half_wheelbase,
                                                                             p.half_track)),
                            ArmDynamics(robot_model.arm))
    inertia = CoupledInertia(robot_config)
    largest = max(np.linalg.eigvals(np.linalg.solve(inertia.matrix_unchecked(q), eq11.mass_matrix(q))).real.max()
                  for q in rng.uniform(-2.5, 2.5, (200, 6)))
    assert 2.0 < largest < 3.0, largest
