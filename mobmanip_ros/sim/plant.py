"""The simulated mobile manipulator: coupled platform-arm dynamics with wheel slip (Eq. 9-16).

Coordinates are the actuators' own, u = (theta_dot_A..D, q_dot_1..6). The
pinocchio whole-body model (planar base + arm) gives the rigid-body terms in
v = (x_dot, y_dot, yaw_dot, q_dot); the wheels drive the base through Eq. 16,

    v = T(yaw, S) u,   T = [[R(yaw) J_c (E - S), 0], [0, I]],

so the plant's equations of motion are those of the Lagrangian in u:

    (T^T M T + J_w) u_dot + T^T (M T_dot u + h(q, v)) + F(u) = tau,

with F the joint and wheel friction. Unlike the controller's block-diagonal
Eq. 11, this keeps the arm's reaction on the platform (the F_rd of Eq. 9).
Friction is integrated linearly-implicitly, so a stiff Coulomb term is stable
at millisecond steps; so is a drive's own velocity loop, k (u_set - u), given as
``velocity_loop`` (a real drive closes it at kHz, far inside one step). A braked
arm joint is held at zero velocity.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.kinematics import planar_rotation
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.odometry import integrate_twist
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.robot_model import FLANGE_FRAME, TCP_FRAME, build_whole_body_model

N_WHEELS = 4
N_ARM = 6


@dataclass(frozen=True)
class PlantParameters:
    """What the real robot has and the nominal model lacks."""

    payload_mass: float = 0.0                                  # kg, at the flange
    payload_com: np.ndarray = field(default_factory=lambda: np.zeros(3))   # m, in the flange frame
    calibration_mass: float = 0.0                              # kg, a known mass added for Eq. 38's calibration
    calibration_com: np.ndarray = field(default_factory=lambda: np.zeros(3))   # m, in the flange frame
    arm_viscous_friction: np.ndarray = field(default_factory=lambda: np.zeros(N_ARM))   # N*m*s/rad
    arm_coulomb_friction: np.ndarray = field(default_factory=lambda: np.zeros(N_ARM))   # N*m
    wheel_viscous_friction: np.ndarray | None = None           # N*m*s/rad; None: the robot config's
    rolling_resistance_coefficient: float | None = None        # None: the robot config's
    coulomb_velocity: float = 0.02                             # rad/s, tanh smoothing of sign()


@dataclass
class PlantState:
    base_pose: np.ndarray       # x, y, yaw in odom
    wheel_angle: np.ndarray     # rad, A-D
    wheel_rate: np.ndarray      # rad/s
    q: np.ndarray               # arm joints, rad
    q_dot: np.ndarray           # rad/s
    time: float = 0.0           # s of simulated time


class MobileManipulatorPlant:
    """Integrates the robot under actuator torques; ``step`` takes the torque, dt and slip explicitly."""

    def __init__(self, cfg: RobotConfig, params: PlantParameters, base_pose: np.ndarray, q_arm: np.ndarray,
                 max_step: float = 1e-3) -> None:
        p = cfg.platform
        self.params = params
        self.mecanum = MecanumKinematics(p.wheel_radius, p.half_wheelbase, p.half_track)
        self.model = build_whole_body_model(cfg)
        flange = self.model.frames[self.model.getFrameId(FLANGE_FRAME)]
        for mass, com in ((params.payload_mass, params.payload_com), (params.calibration_mass, params.calibration_com)):
            if mass > 0:      # point masses fixed to the flange
                payload = pin.Inertia(mass, flange.placement.act(np.asarray(com, float)), np.zeros((3, 3)))
                self.model.appendBodyToJoint(flange.parentJoint, payload, pin.SE3.Identity())
        self.data = self.model.createData()
        self.tcp_frame = self.model.getFrameId(TCP_FRAME)
        self.wheel_inertia = p.wheel_inertia
        self.wheel_viscous = np.asarray(params.wheel_viscous_friction if params.wheel_viscous_friction is not None
                                        else p.wheel_viscous_friction, dtype=float)
        mu = (params.rolling_resistance_coefficient if params.rolling_resistance_coefficient is not None
              else p.rolling_resistance_coefficient)
        total_mass = sum(i.mass for i in self.model.inertias)
        self.rolling_torque = mu * p.wheel_radius * total_mass * float(np.linalg.norm(cfg.gravity)) / N_WHEELS
        self.max_step = max_step
        # Per-step constants and buffers (the fake hardware steps the plant every control period).
        pp = params
        self._viscous = np.concatenate([self.wheel_viscous, np.asarray(pp.arm_viscous_friction, float)])
        self._coulomb = np.concatenate([np.full(N_WHEELS, self.rolling_torque),
                                        np.asarray(pp.arm_coulomb_friction, float)])
        self._t = np.zeros((3 + N_ARM, N_WHEELS + N_ARM))       # T of Eq. 16; its arm block is constant
        self._t[3:, N_WHEELS:] = np.eye(N_ARM)
        self._lower = np.tril_indices(3 + N_ARM, -1)
        self._diagonal = np.diag_indices(N_WHEELS + N_ARM)
        self.state = PlantState(finite_vector("base_pose", base_pose, 3).copy(), np.zeros(N_WHEELS),
                                np.zeros(N_WHEELS), finite_vector("q_arm", q_arm, N_ARM).copy(), np.zeros(N_ARM))

    def _friction(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Friction torques F(u) and their slopes dF/du (diagonal)."""
        vs = self.params.coulomb_velocity
        th = np.tanh(u / vs)
        return self._viscous * u + self._coulomb * th, self._viscous + self._coulomb * (1.0 - th**2) / vs

    def _substep(self, tau: np.ndarray, dt: float, slip: np.ndarray, braked: np.ndarray,
                 loop_gain: np.ndarray, loop_target: np.ndarray) -> None:
        s = self.state
        yaw = s.base_pose[2]
        jc_slip = self.mecanum.forward_matrix * (1.0 - slip)          # J_c (E - S)
        t = self._t
        t[:3, :N_WHEELS] = planar_rotation(yaw) @ jc_slip
        u = np.concatenate([s.wheel_rate, s.q_dot])
        v = t @ u
        c, sn = np.cos(yaw), np.sin(yaw)
        d_rotation = np.array([[-sn, -c, 0.0], [c, -sn, 0.0], [0.0, 0.0, 0.0]])
        t_dot_u = np.concatenate([v[2] * d_rotation @ jc_slip @ s.wheel_rate, np.zeros(N_ARM)])
        q_wb = np.concatenate([s.base_pose, s.q])
        m = pin.crba(self.model, self.data, q_wb)       # upper triangle
        m[self._lower] = m.T[self._lower]
        h = pin.nonLinearEffects(self.model, self.data, q_wb, v)
        m_u = t.T @ m @ t
        friction, slope = self._friction(u)
        m_u[self._diagonal[0][:N_WHEELS], self._diagonal[1][:N_WHEELS]] += self.wheel_inertia
        m_u[self._diagonal] += dt * (slope + loop_gain)     # linearly implicit friction and velocity loop
        rhs = tau + loop_gain * (loop_target - u) - t.T @ (m @ t_dot_u + h) - friction
        if braked.any():
            free = np.concatenate([np.ones(N_WHEELS, bool), ~braked])
            u_dot = np.zeros_like(u)
            u_dot[free] = np.linalg.solve(m_u[np.ix_(free, free)], rhs[free])
        else:
            free = None
            u_dot = np.linalg.solve(m_u, rhs)
        u_new = u + dt * u_dot if free is None else np.where(free, u + dt * u_dot, 0.0)
        s.wheel_rate, s.q_dot = u_new[:N_WHEELS], u_new[N_WHEELS:]
        s.wheel_angle = s.wheel_angle + dt * s.wheel_rate
        s.q = s.q + dt * s.q_dot
        s.base_pose = integrate_twist(s.base_pose, jc_slip @ s.wheel_rate, dt)
        s.time += dt

    def step(self, tau: np.ndarray, dt: float, slip: np.ndarray | None = None,
             braked: np.ndarray | None = None,
             velocity_loop: tuple[np.ndarray, np.ndarray] | None = None) -> PlantState:
        """Advance ``dt`` seconds (in sub-steps of at most ``max_step``) under actuator torques ``tau`` (10), plus
        ``velocity_loop`` = (gain N m s/rad, target rad/s) per actuator (0 gain: none)."""
        tau = finite_vector("tau", tau, N_WHEELS + N_ARM)
        slip_v = np.zeros(N_WHEELS) if slip is None else finite_vector("slip", slip, N_WHEELS)
        if np.any(np.abs(slip_v) > 1.0):
            raise ValueError(f"slip ratios must lie in [-1, 1], got {slip_v.tolist()}")
        braked_v = np.zeros(N_ARM, bool) if braked is None else np.asarray(braked, bool)
        gain, target = (np.zeros(N_WHEELS + N_ARM), np.zeros(N_WHEELS + N_ARM)) if velocity_loop is None \
            else velocity_loop
        n = max(1, int(np.ceil(dt / self.max_step - 1e-9)))
        for _ in range(n):
            self._substep(tau, dt / n, slip_v, braked_v, gain, target)
        return self.state

    def body_twist(self, slip: np.ndarray | None = None) -> np.ndarray:
        """The platform's true twist (v_x, v_y, omega) in base_link (Eq. 16)."""
        slip_v = np.zeros(N_WHEELS) if slip is None else slip
        return self.mecanum.forward_matrix @ ((1.0 - slip_v) * self.state.wheel_rate)

    def tcp_pose(self) -> pin.SE3:
        """The TCP in odom (true)."""
        pin.framesForwardKinematics(self.model, self.data, np.concatenate([self.state.base_pose, self.state.q]))
        return self.data.oMf[self.tcp_frame].copy()

    def energy(self) -> float:
        """Kinetic plus potential energy (J), for conservation checks."""
        s = self.state
        q_wb = np.concatenate([s.base_pose, s.q])
        t = np.zeros((3 + N_ARM, N_WHEELS + N_ARM))
        t[:3, :N_WHEELS] = planar_rotation(s.base_pose[2]) @ self.mecanum.forward_matrix
        t[3:, N_WHEELS:] = np.eye(N_ARM)
        v = t @ np.concatenate([s.wheel_rate, s.q_dot])
        kinetic = pin.computeKineticEnergy(self.model, self.data, q_wb, v)
        potential = pin.computePotentialEnergy(self.model, self.data, q_wb)
        return float(kinetic + potential + 0.5 * self.wheel_inertia * s.wheel_rate @ s.wheel_rate)
