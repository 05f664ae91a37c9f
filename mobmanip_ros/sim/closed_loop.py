"""The whole control loop without ROS: planner -> controller -> plant, faster than real time.

The same core and plant code the nodes run, stepped in one thread: at every
control period the planner advances, the controller computes torques from the
plant's state, and the plant integrates them after ``delay`` seconds (the
feedback-to-torque latency of a deployment). Used by the benchmarks, the
experiments and the tests that pin down how the gains depend on latency.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from mobmanip_ros.core.arbitration import PlannerParameters, WholeBodyPlanner
from mobmanip_ros.core.controllers import (
    ActuatorReference,
    ActuatorState,
    Controller,
    HybridController,
    PidController,
    SlidingModeController,
    saturate,
)
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics, PlatformDynamics
from mobmanip_ros.core.kinematics import WholeBodyKinematics
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.robot_model import RobotModel
from mobmanip_ros.core.sliding_mode import SlidingModeGains
from mobmanip_ros.sim.plant import MobileManipulatorPlant, PlantParameters

HOME = np.array([0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0])
"""The arm posture the fake hardware starts in (config/fake_hardware.yaml)."""

DEFAULT_PID = dict(kp=[20.0] * 4 + [600.0, 600.0, 400.0, 80.0, 80.0, 60.0],
                   ki=[5.0] * 4 + [300.0, 300.0, 200.0, 40.0, 40.0, 30.0],
                   kd=[2.0] * 4 + [60.0, 60.0, 40.0, 8.0, 8.0, 6.0],
                   integral_limit=[2.0] * 4 + [40.0, 40.0, 30.0, 8.0, 8.0, 8.0])
"""config/hybrid_controller.yaml's PID defaults."""


@dataclass
class LoopLog:
    """Everything a run produced, one row per control period."""

    time: list[float] = field(default_factory=list)
    tcp_true: list[np.ndarray] = field(default_factory=list)
    tcp_reference: list[np.ndarray] = field(default_factory=list)
    base_true: list[np.ndarray] = field(default_factory=list)
    torque: list[np.ndarray] = field(default_factory=list)
    feedforward: list[np.ndarray] = field(default_factory=list)
    feedback: list[np.ndarray] = field(default_factory=list)
    joint_error: list[np.ndarray] = field(default_factory=list)
    state: list[str] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


def make_controller(mode: str, robot: RobotConfig, gains: SlidingModeGains | None = None,
                    identified_arm: ArmDynamics | None = None) -> tuple[Controller, CombinedDynamics]:
    """The controller of ``mode`` on the nominal model (as hybrid_controller builds it)."""
    p = robot.platform
    arm = ArmDynamics(RobotModel.from_config(robot).arm)
    combined = CombinedDynamics(PlatformDynamics(robot, MecanumKinematics(p.wheel_radius, p.half_wheelbase,
                                                                          p.half_track)), arm)
    gains = gains or SlidingModeGains()
    if mode == "hybrid":
        return HybridController(combined, gains, identified_arm), combined
    if mode == "smc":
        return SlidingModeController(np.diag(combined.mass_matrix(HOME)), gains), combined
    if mode == "pid":
        return PidController(*(np.array(DEFAULT_PID[k]) for k in ("kp", "ki", "kd", "integral_limit"))), combined
    raise ValueError(f"unknown controller mode {mode!r}")


class OfflineLoop:
    """One robot, one controller, one plant; ``run`` drives it through goals."""

    def __init__(self, robot: RobotConfig, controller: Controller, plant_params: PlantParameters,
                 rate: float = 250.0, delay: float = 0.002, planner_params: PlannerParameters | None = None,
                 slip: Callable[[float], np.ndarray] | None = None, physics_step: float = 1e-3) -> None:
        p = robot.platform
        model = RobotModel.from_config(robot)
        self.kinematics = WholeBodyKinematics(model, MecanumKinematics(p.wheel_radius, p.half_wheelbase,
                                                                       p.half_track))
        limits = np.concatenate([np.full(4, p.wheel_velocity_limit), robot.arm.velocity_limit])
        self.planner = WholeBodyPlanner(self.kinematics, planner_params or PlannerParameters(), limits,
                                        robot.arm.position_limit)
        self.plant = MobileManipulatorPlant(robot, plant_params, np.zeros(3), HOME, max_step=physics_step)
        self.controller = controller
        self.effort_limits = np.concatenate([np.full(4, p.wheel_effort_limit), robot.arm.effort_limit])
        self.dt, self.delay, self.physics_step = 1.0 / rate, delay, physics_step
        self.slip = slip or (lambda t: np.zeros(4))
        self.planner.reset(np.zeros(4), HOME, np.zeros(3))
        self._pending: list[tuple[float, np.ndarray]] = []
        self._applied = np.zeros(10)
        self._applied_integral = np.zeros(10)
        self.time = 0.0

    def _measured(self) -> ActuatorState:
        s = self.plant.state
        return ActuatorState(np.concatenate([s.wheel_angle, s.q]), np.concatenate([s.wheel_rate, s.q_dot]))

    def _advance_plant(self, until: float) -> None:
        while self.time < until - 1e-12:
            while self._pending and self._pending[0][0] <= self.time + 1e-12:
                self._applied = self._pending.pop(0)[1]
            step = min(self.physics_step, until - self.time)
            if self._pending:
                step = min(step, max(self._pending[0][0] - self.time, 1e-6))
            self.plant.step(self._applied, step, self.slip(self.time))
            self._applied_integral += self._applied * step
            self.time += step

    def control_step(self, log: LoopLog) -> None:
        """One control period: plan, control from the measured state, send with ``delay``, integrate."""
        s = self.plant.state
        status = self.planner.step(self.dt, measured=(s.base_pose, s.q))
        state = self._measured()
        reference = ActuatorReference(self.planner.position, self.planner.velocity, self.planner.acceleration)
        out = self.controller.compute(state, reference, self.dt)
        torque, _ = saturate(out.torque, self.effort_limits)
        self._pending.append((self.time + self.delay, torque))
        log.time.append(self.time)
        log.tcp_true.append(self.plant.tcp_pose().translation)
        log.tcp_reference.append(self.planner.tcp_pose().translation)
        log.base_true.append(s.base_pose.copy())
        log.torque.append(torque)
        log.feedforward.append(out.feedforward)
        log.feedback.append(out.feedback)
        log.joint_error.append(state.position - reference.position)
        log.state.append(status.state)
        self._advance_plant(self.time + self.dt)

    def track(self, reference: Callable[[float], ActuatorReference], duration: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Follow ``reference(t)`` for ``duration`` s with the controller; returns (times, arm positions, the mean
        arm torque over each period) at the control rate, as the fake drives report them."""
        times, positions, torques = [], [], []
        t0 = self.time
        while self.time - t0 < duration:
            out = self.controller.compute(self._measured(), reference(self.time - t0), self.dt)
            torque, _ = saturate(out.torque, self.effort_limits)
            self._pending.append((self.time + self.delay, torque))
            times.append(self.time)
            positions.append(self.plant.state.q.copy())
            start, before = self.time, self._applied_integral.copy()
            self._advance_plant(self.time + self.dt)
            torques.append((self._applied_integral - before)[4:] / (self.time - start))
        return np.array(times), np.array(positions), np.array(torques)

    def run(self, goals: Sequence[np.ndarray], duration_per_goal: float, settle: float = 1.0,
            log: LoopLog | None = None) -> LoopLog:
        """Each goal (TCP position, tool orientation kept) until held ``settle`` s or ``duration_per_goal``."""
        log = log or LoopLog()
        rotation = self.plant.tcp_pose().rotation
        for goal in goals:
            self.planner.set_goal(np.asarray(goal, float), rotation)
            start, reached_for = self.time, 0.0
            while self.time - start < duration_per_goal and reached_for < settle:
                self.control_step(log)
                reached_for = reached_for + self.dt if log.state[-1] == "reached" else 0.0
        return log


def fake_hardware_plant() -> PlantParameters:
    """The fake hardware's true robot (config/fake_hardware.yaml): a payload and joint friction."""
    return PlantParameters(payload_mass=1.5, payload_com=np.array([0.0, 0.0, 0.05]),
                           arm_viscous_friction=np.array([0.8, 0.8, 0.6, 0.2, 0.2, 0.2]),
                           arm_coulomb_friction=np.array([1.5, 1.5, 1.0, 0.4, 0.4, 0.4]))
