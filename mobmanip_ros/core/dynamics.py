"""Rigid-body dynamics: the arm (Eq. 8, 31), the platform in wheel space (Eq. 9-10), combined (Eq. 11).

The arm terms come from pinocchio (CRBA, Coriolis matrix, generalized
gravity, RNEA, joint torque regressor). The platform's wheel-space model is
derived from its Lagrangian (see ``PlatformDynamics``).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.robot_model import placement_se3

N_ARM = 6


class ArmDynamics:
    """Eq. 8: tau = H(q) q_dd + C(q, q_d) q_d + G(q), the regressor of Eq. 31, and joint friction.

    Friction (viscous F_v and Coulomb F_c per joint) is zero on the nominal model;
    an identified model (``with_parameters``) carries the identified values. It is fixed at construction
    (read-only copies), so the hot path knows once whether there is any.
    """

    def __init__(self, model: pin.Model, viscous_friction: ArrayLike | None = None,
                 coulomb_friction: ArrayLike | None = None, sign_velocity: float = 0.02) -> None:
        self.model = model
        self.data = model.createData()
        self.n = model.nv
        self.viscous_friction = _fixed(np.zeros(self.n) if viscous_friction is None else finite_vector(
            "viscous_friction", viscous_friction, self.n))
        self.coulomb_friction = _fixed(np.zeros(self.n) if coulomb_friction is None else finite_vector(
            "coulomb_friction", coulomb_friction, self.n))
        self.sign_velocity = sign_velocity
        self._frictionless = not (self.viscous_friction.any() or self.coulomb_friction.any())

    def with_parameters(self, inertial_parameters: ArrayLike, viscous_friction: ArrayLike,
                        coulomb_friction: ArrayLike) -> ArmDynamics:
        """A copy carrying ``inertial_parameters`` (the regressor's order: 10 per link, then the n rotor
        inertias) and this friction."""
        params = finite_vector("inertial_parameters", inertial_parameters, 11 * self.n)
        model = self.model.copy()
        for j in range(1, model.njoints):
            model.inertias[j] = pin.Inertia.FromDynamicParameters(params[10 * (j - 1):10 * j])
        model.armature[:] = params[10 * self.n:]
        return ArmDynamics(model, viscous_friction, coulomb_friction, self.sign_velocity)

    def friction(self, v: ArrayLike) -> NDArray[np.float64]:
        """F_v q_d + F_c sign(q_d), the sign smoothed by tanh over ``sign_velocity``."""
        return self._friction(finite_vector("q_dot", v, self.n))

    def _friction(self, v: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.viscous_friction * v + self.coulomb_friction * np.tanh(v / self.sign_velocity)

    def _state(self, q: ArrayLike, v: ArrayLike | None = None) -> tuple[np.ndarray, np.ndarray]:
        qv = finite_vector("q", q, self.n)
        vv = np.zeros(self.n) if v is None else finite_vector("q_dot", v, self.n)
        return qv, vv

    def mass_matrix(self, q: ArrayLike) -> NDArray[np.float64]:
        """H(q), symmetric positive definite (CRBA)."""
        return self.mass_matrix_unchecked(finite_vector("q", q, self.n))

    def mass_matrix_unchecked(self, q: NDArray[np.float64]) -> NDArray[np.float64]:
        """``mass_matrix`` of the caller's finite float vector of n (not checked: the control law's hot path).
        pinocchio's Python ``crba`` returns a new array with the lower triangle filled in from the upper."""
        return pin.crba(self.model, self.data, q)

    def bias_unchecked(self, q: NDArray[np.float64], v: NDArray[np.float64],
                       v_ref: NDArray[np.float64]) -> NDArray[np.float64]:
        """C(q, v) v_ref + G(q) + friction(v_ref): Eq. 8 beyond H q_dd along a reference, the Coriolis matrix at the
        measured rate v (the hybrid law's feed-forward, Eq. 11), for the caller's finite float vectors of n (not
        checked: the control law's hot path)."""
        tau = (pin.computeCoriolisMatrix(self.model, self.data, q, v) @ v_ref
               + pin.computeGeneralizedGravity(self.model, self.data, q))
        return tau if self._frictionless else tau + self._friction(v_ref)

    def coriolis_matrix(self, q: ArrayLike, v: ArrayLike) -> NDArray[np.float64]:
        """C(q, q_d) such that H_dot - 2C is skew-symmetric."""
        qv, vv = self._state(q, v)
        return pin.computeCoriolisMatrix(self.model, self.data, qv, vv).copy()

    def gravity(self, q: ArrayLike) -> NDArray[np.float64]:
        """G(q)."""
        qv, _ = self._state(q)
        return pin.computeGeneralizedGravity(self.model, self.data, qv).copy()

    def inverse_dynamics(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        """Joint torques for (q, q_d, q_dd) by RNEA."""
        qv, vv = self._state(q, v)
        return pin.rnea(self.model, self.data, qv, vv, finite_vector("q_ddot", a, self.n)).copy()

    def forward_dynamics(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> NDArray[np.float64]:
        """Joint accelerations under torques (ABA)."""
        qv, vv = self._state(q, v)
        return pin.aba(self.model, self.data, qv, vv, finite_vector("tau", tau, self.n)).copy()

    def regressor(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> NDArray[np.float64]:
        """W(q, q_d, q_dd) of Eq. 31, n x 11n: tau = W @ inertial_parameters().

        Columns per link: m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz
        (pinocchio's order; inertia about the joint-frame origin); then one column
        per joint for its rotor inertia (armature), which adds I_a q_dd to its torque.
        """
        qv, vv = self._state(q, v)
        av = finite_vector("q_ddot", a, self.n)
        links = pin.computeJointTorqueRegressor(self.model, self.data, qv, vv, av)
        return np.hstack([links, np.diag(av)])

    def inertial_parameters(self) -> NDArray[np.float64]:
        """The model's own P of Eq. 29 stacked per link in the regressor's column order, then the rotor inertias."""
        links = [self.model.inertias[j].toDynamicParameters() for j in range(1, self.model.njoints)]
        return np.concatenate(links + [self.model.armature])


class WheelInternalMode:
    """The wheel combination n that moves only the wheels: J_c n = 0 (Eq. 13), so four wheels on three platform
    DOF turn against each other while the rollers spin. Only the wheels' own J_w resists it (Eq. 10: J n = J_w n),
    9 % of a wheel's inertia in the platform's motions (the diagonal of J), so gains set per wheel for the
    platform are ten times too stiff there: a PID at 100 Hz with 10 ms latency limit-cycles the mode at
    37 rad/s. ``apply`` scales a per-wheel torque's part along n by ``scale`` = J_w / mean diag(J), the same
    gains per unit of inertia, and leaves every torque that moves the platform as it is.
    """

    def __init__(self, direction: NDArray[np.float64], scale: float) -> None:
        self.direction = direction / np.linalg.norm(direction)
        self.scale = scale

    def apply(self, wheel_torque: NDArray[np.float64]) -> NDArray[np.float64]:
        """``wheel_torque`` (4, N m) with its part along the internal mode scaled by ``scale``."""
        n = self.direction
        return wheel_torque - (1.0 - self.scale) * float(n @ wheel_torque) * n

    def apply_to_actuators(self, torque: NDArray[np.float64]) -> NDArray[np.float64]:
        """``torque`` of the 10 actuators (wheels first), changed in place: its wheels' part through ``apply``."""
        torque[:4] = self.apply(torque[:4])
        return torque


class PlatformDynamics:
    """Eq. 9-10 in wheel space: T_M = J theta_dd + f theta_d + N.

    Derivation (docs/paper-mapping.md): with body twist xi = J_c theta_d, the
    kinetic energy is 1/2 xi^T diag(m, m, J_z) xi + 1/2 J_w |theta_d|^2, so the
    wheel-space mass matrix is J = J_c^T diag(m, m, J_z) J_c + J_w I. For the
    X-arranged wheels its entries are the paper's A, B, C, D with (W+L)^2 in
    place of the printed (W+L), in wheel order FL, FR, RL, RR.

    ``m`` is the whole translating mass (platform plus the arm it carries),
    ``J_z`` the platform's yaw inertia plus the arm's mass at its mount radius.
    N is rolling resistance mu R F_N sign(theta_d) with F_N = m g / 4 per wheel
    (assumption (b) of §2.1), its sign smoothed by tanh over ``sign_velocity``.
    """

    def __init__(self, cfg: RobotConfig, mecanum: MecanumKinematics, sign_velocity: float = 0.05) -> None:
        p = cfg.platform
        arm_mass = float(np.sum(cfg.arm.mass))
        mount_xy = placement_se3(cfg.arm.mount).translation[:2]
        self.translating_mass = p.mass + arm_mass
        self.yaw_inertia = p.yaw_inertia + arm_mass * float(mount_xy @ mount_xy)
        self.wheel_inertia = p.wheel_inertia
        self.viscous_friction = np.asarray(p.wheel_viscous_friction, dtype=float)
        self.wheel_radius = p.wheel_radius
        g = float(np.linalg.norm(cfg.gravity))
        self.rolling_torque = p.rolling_resistance_coefficient * p.wheel_radius * self.translating_mass * g / 4.0
        self.sign_velocity = sign_velocity
        jc = self._jc = mecanum.forward_matrix
        body = np.diag([self.translating_mass, self.translating_mass, self.yaw_inertia])
        self._mass = jc.T @ body @ jc + self.wheel_inertia * np.eye(4)

    def mass_matrix(self) -> NDArray[np.float64]:
        """J of Eq. 10 (4x4, kg m^2), wheel order A-D."""
        return self._mass.copy()

    def internal_mode(self) -> WheelInternalMode:
        """The wheels' internal mode of this platform (see ``WheelInternalMode``)."""
        direction = np.linalg.svd(self._jc)[2][-1]
        return WheelInternalMode(direction, self.wheel_inertia / float(np.mean(np.diag(self._mass))))

    def resistance(self, wheel_rates: ArrayLike, manipulator_force: float = 0.0) -> NDArray[np.float64]:
        """N of Eq. 10: rolling resistance plus R F_rd / 4 of the arm's push along the motion (Eq. 9)."""
        return self._resistance(finite_vector("wheel_rates", wheel_rates, 4), manipulator_force)

    def _resistance(self, rates: NDArray[np.float64], manipulator_force: float) -> NDArray[np.float64]:
        return self.rolling_torque * np.tanh(rates / self.sign_velocity) + self.wheel_radius * manipulator_force / 4.0

    def inverse_dynamics(self, wheel_rates: ArrayLike, wheel_accelerations: ArrayLike,
                         manipulator_force: float = 0.0) -> NDArray[np.float64]:
        """Wheel torques T_M (N m) of Eq. 10."""
        rates = finite_vector("wheel_rates", wheel_rates, 4)
        acc = finite_vector("wheel_accelerations", wheel_accelerations, 4)
        return self._mass @ acc + self.viscous_friction * rates + self._resistance(rates, manipulator_force)

    def bias_unchecked(self, wheel_rates: NDArray[np.float64]) -> NDArray[np.float64]:
        """f theta_d + N of Eq. 10 without the arm's push, for the caller's finite float vector of 4 (not checked:
        the control law's hot path)."""
        return self.viscous_friction * wheel_rates + self.rolling_torque * np.tanh(wheel_rates / self.sign_velocity)


class CombinedDynamics:
    """Eq. 11: the block-diagonal model [T_M; tau] of wheels and arm, used for feed-forward."""

    def __init__(self, platform: PlatformDynamics, arm: ArmDynamics) -> None:
        self.platform = platform
        self.arm = arm

    def inverse_dynamics(self, q_arm: ArrayLike, velocities: ArrayLike,
                         accelerations: ArrayLike) -> NDArray[np.float64]:
        """Actuator torques (wheels A-D, arm joints) for actuator velocities and accelerations (10 each)."""
        v = finite_vector("velocities", velocities, 10)
        a = finite_vector("accelerations", accelerations, 10)
        return np.concatenate([self.platform.inverse_dynamics(v[:4], a[:4]),
                               self.arm.inverse_dynamics(q_arm, v[4:], a[4:])])

    def mass_matrix(self, q_arm: ArrayLike) -> NDArray[np.float64]:
        """The 10x10 block-diagonal inertia of Eq. 11."""
        out = np.zeros((10, 10))
        out[:4, :4] = self.platform.mass_matrix()
        out[4:, 4:] = self.arm.mass_matrix(q_arm)
        return out

    def mass_matrix_unchecked(self, q_arm: NDArray[np.float64], arm: ArmDynamics | None = None) -> NDArray[np.float64]:
        """``mass_matrix`` with the H(q) of ``arm`` (default: this model's), for the caller's finite float vector of 6
        (not checked: the control law's hot path)."""
        out = np.zeros((10, 10))
        out[:4, :4] = self.platform._mass
        out[4:, 4:] = (arm or self.arm).mass_matrix_unchecked(q_arm)
        return out

    def bias_unchecked(self, q_arm: NDArray[np.float64], v_arm: NDArray[np.float64], v_ref: NDArray[np.float64],
                       arm: ArmDynamics | None = None) -> NDArray[np.float64]:
        """Eq. 11 beyond M a along the actuator rates ``v_ref`` (10): the wheels' f theta_d + N (Eq. 10), the arm's
        C(q, v) v_ref + G(q) + friction (Eq. 8, ``arm``'s, default this model's); not checked."""
        return np.concatenate([self.platform.bias_unchecked(v_ref[:4]),
                               (arm or self.arm).bias_unchecked(q_arm, v_arm, v_ref[4:])])


def _fixed(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """A read-only copy."""
    out = np.array(values, dtype=float)
    out.setflags(write=False)
    return out
