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

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.kinematics import planar_rotation
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.odometry import arc_step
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
        self._forward = self.mecanum.forward_matrix
        self._t_dot_u = np.zeros(3 + N_ARM)                 # T_dot u: its arm part is zero
        self._q_wb = np.zeros(3 + N_ARM)                    # (x, y, yaw, q), the whole-body configuration
        self._no_slip = np.zeros(N_WHEELS)
        self.state = PlantState(finite_vector("base_pose", base_pose, 3).copy(), np.zeros(N_WHEELS),
                                np.zeros(N_WHEELS), finite_vector("q_arm", q_arm, N_ARM).copy(), np.zeros(N_ARM))

    def _friction(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Friction torques F(u) and their slopes dF/du (diagonal)."""
        vs = self.params.coulomb_velocity
        th = np.tanh(u / vs)
        return self._viscous * u + self._coulomb * th, self._viscous + self._coulomb * (1.0 - th**2) / vs

    def _substep(self, tau: np.ndarray, dt: float, slip: np.ndarray, braked: np.ndarray | None,
                 velocity_loop: tuple[np.ndarray, np.ndarray] | None) -> None:
        """One linearly implicit Euler step of the equations of motion (module docstring); ``braked``: None when
        no joint is, ``velocity_loop``: None when no drive closes one."""
        s = self.state
        yaw = s.base_pose[2]
        c, sn = np.cos(yaw), np.sin(yaw)
        jc_slip = self._forward * (1.0 - slip)          # J_c (E - S)
        t = self._t
        t[:3, :N_WHEELS] = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]]) @ jc_slip    # R(yaw) J_c (E - S)
        u = np.concatenate([s.wheel_rate, s.q_dot])
        v = t @ u
        d_rotation = np.array([[-sn, -c, 0.0], [c, -sn, 0.0], [0.0, 0.0, 0.0]])
        t_dot_u = self._t_dot_u                         # its arm part stays zero
        t_dot_u[:3] = v[2] * d_rotation @ jc_slip @ s.wheel_rate
        q_wb = self._q_wb
        q_wb[:3], q_wb[3:] = s.base_pose, s.q
        m = pin.crba(self.model, self.data, q_wb)       # the Python binding returns it symmetric, filled in
        h = pin.nonLinearEffects(self.model, self.data, q_wb, v)
        m_u = t.T @ m @ t
        friction, slope = self._friction(u)
        diagonal = m_u.reshape(-1)[::N_WHEELS + N_ARM + 1]      # a view of m_u's diagonal
        diagonal[:N_WHEELS] += self.wheel_inertia
        if velocity_loop is None:
            diagonal += dt * slope                      # linearly implicit friction
            rhs = tau - t.T @ (m @ t_dot_u + h) - friction
        else:
            gain, target = velocity_loop
            diagonal += dt * (slope + gain)             # ... and velocity loop
            rhs = tau + gain * (target - u) - t.T @ (m @ t_dot_u + h) - friction
        if braked is None:
            u_new = u + dt * _solve(m_u, rhs)
        else:
            free = np.concatenate([np.ones(N_WHEELS, bool), ~braked])
            u_dot = np.zeros_like(u)
            u_dot[free] = _solve(m_u[np.ix_(free, free)], rhs[free])
            u_new = np.where(free, u + dt * u_dot, 0.0)
        s.wheel_rate, s.q_dot = u_new[:N_WHEELS], u_new[N_WHEELS:]
        s.wheel_angle = s.wheel_angle + dt * s.wheel_rate
        s.q = s.q + dt * s.q_dot
        twist = jc_slip @ s.wheel_rate                  # Eq. 2 over the step, along the exact arc
        x, y, heading = s.base_pose.tolist()
        vx, vy, omega = twist.tolist()
        if not math.isfinite(x + y + heading + vx + vy + omega):     # a sum is finite iff its terms are (or it
            finite_vector("twist", twist, 3)                        # overflowed): name the culprit
            finite_vector("pose", s.base_pose, 3)
        s.base_pose = np.array(arc_step(x, y, heading, vx * dt, vy * dt, omega * dt))
        s.time += dt

    def step(self, tau: np.ndarray, dt: float, slip: np.ndarray | None = None,
             braked: np.ndarray | None = None,
             velocity_loop: tuple[np.ndarray, np.ndarray] | None = None) -> PlantState:
        """Advance ``dt`` seconds (in sub-steps of at most ``max_step``) under actuator torques ``tau`` (10), plus
        ``velocity_loop`` = (gain N m s/rad, target rad/s) per actuator (0 gain: none)."""
        if dt < 0:
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        tau = finite_vector("tau", tau, N_WHEELS + N_ARM)
        slip_v = self._no_slip if slip is None else finite_vector("slip", slip, N_WHEELS)
        if slip is not None and max(map(abs, slip_v.tolist())) > 1.0:
            raise ValueError(f"slip ratios must lie in [-1, 1], got {slip_v.tolist()}")
        braked_v = None if braked is None else np.asarray(braked, bool)
        if braked_v is not None and not braked_v.any():
            braked_v = None
        n = max(1, math.ceil(dt / self.max_step - 1e-9))
        for _ in range(n):
            self._substep(tau, dt / n, slip_v, braked_v, velocity_loop)
        return self.state

    def body_twist(self, slip: np.ndarray | None = None) -> np.ndarray:
        """The platform's true twist (v_x, v_y, omega) in base_link (Eq. 16)."""
        slip_v = self._no_slip if slip is None else slip
        return self._forward @ ((1.0 - slip_v) * self.state.wheel_rate)

    def tcp_pose(self) -> pin.SE3:
        """The TCP in odom (true)."""
        pin.framesForwardKinematics(self.model, self.data, np.concatenate([self.state.base_pose, self.state.q]))
        return self.data.oMf[self.tcp_frame].copy()

    def tcp_position(self) -> np.ndarray:
        """The TCP's position in odom (true): ``tcp_pose().translation``, placing the TCP frame alone."""
        q_wb = self._q_wb
        q_wb[:3], q_wb[3:] = self.state.base_pose, self.state.q
        pin.forwardKinematics(self.model, self.data, q_wb)
        return pin.updateFramePlacement(self.model, self.data, self.tcp_frame).translation.copy()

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


def _solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x of a x = b by LAPACK's LU (what ``np.linalg.solve`` calls, without its per-call checks)."""
    _, _, x, info = lapack.dgesv(a, b)
    if info > 0:
        raise np.linalg.LinAlgError("Singular matrix")
    return x
