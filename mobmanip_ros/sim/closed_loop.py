"""The whole control loop without ROS: planner -> controller -> plant, faster than real time.

The same core and plant code the nodes run, stepped in one thread: at every
control period the planner advances, the control stack (``control/stack.py``,
built as the hybrid_controller node builds its own) computes torques from the
plant's state, and the plant integrates them after ``delay`` seconds (the
feedback-to-torque latency of a deployment). Used by the benchmarks, the
experiments and the tests that pin down how the gains depend on latency.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from mobmanip_ros.control.stack import ControlStack, Tracked
from mobmanip_ros.core.arbitration import PlannerParameters, WholeBodyPlanner
from mobmanip_ros.core.controllers import ActuatorReference, ActuatorState
from mobmanip_ros.core.kinematics import N_WHEELS
from mobmanip_ros.core.models import whole_body_kinematics
from mobmanip_ros.core.odometry import integrate_wheel_increments, wrap_angle
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.traction import TractionEstimator
from mobmanip_ros.core.trajectories import WholeBodyTrajectory
from mobmanip_ros.sim.plant import MobileManipulatorPlant, PlantParameters
from mobmanip_ros.sim.true_robot import true_robot

COMPUTE_PARTS = ("trajectory", "inputs", "planner", "law", "logging", "plant")
"""Where a control period's time goes (``LoopLog.compute_time``): sampling the trajectory and tracking it
(``follow`` only), the measured state and traction estimate, the planner step, the control law with its
saturation, logging, and integrating the plant until the next period."""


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
    position: list[np.ndarray] = field(default_factory=list)            # measured actuator positions
    velocity: list[np.ndarray] = field(default_factory=list)            # measured actuator rates
    reference_velocity: list[np.ndarray] = field(default_factory=list)  # the planner's actuator rates
    base_estimate: list[np.ndarray] = field(default_factory=list)       # the pose the planner was given
    tcp_desired: list[np.ndarray] = field(default_factory=list)         # the trajectory's TCP (``follow``)
    base_desired: list[np.ndarray] = field(default_factory=list)
    slip: list[np.ndarray] = field(default_factory=list)                # slip ratio applied, per wheel
    traction: list[float] = field(default_factory=list)                 # what the planner was told (1: none)
    compute_time: list[tuple[float, ...]] = field(default_factory=list)     # s per period, one per COMPUTE_PARTS

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


class OfflineLoop:
    """One robot, one control stack (``control.stack``, as the node builds it), one plant; ``run`` drives it
    through goals."""

    def __init__(self, robot: RobotConfig, stack: ControlStack, plant_params: PlantParameters, delay: float = 0.002,
                 planner_params: PlannerParameters | None = None, slip: Callable[[float], np.ndarray] | None = None,
                 physics_step: float = 1e-3,
                 localisation: str = "external", wheel_velocity_noise: float = 0.0, seed: int = 0,
                 estimate_traction: bool = False) -> None:
        """``localisation``: the platform pose the planner closes its outer loop on, "external" (the true pose,
        as from a motion-capture or vision system) or "odometry" (dead reckoning of the measured wheel angles,
        as the wheel_odometry node does: slip is invisible to it). ``wheel_velocity_noise``: std of the noise on
        the measured hub speeds (rad/s). ``estimate_traction`` (external localisation only): feed the planner
        the wheels' traction, estimated from the localised and the odometric platform motion (``core/traction``)."""
        if estimate_traction and localisation != "external":
            raise ValueError("traction can only be estimated with an external localisation")
        if localisation not in ("external", "odometry"):
            raise ValueError(f"localisation must be 'external' or 'odometry', got {localisation!r}")
        p = robot.platform
        self.kinematics = whole_body_kinematics(robot)
        self.planner = WholeBodyPlanner(self.kinematics, planner_params or PlannerParameters(), stack.velocity_limits,
                                        robot.arm.position_limit)
        home = robot.arm.home_posture
        self.plant = MobileManipulatorPlant(robot, plant_params, np.zeros(3), home, max_step=physics_step)
        self.stack, self.controller = stack, stack.controller
        self.dt, self.delay, self.physics_step = stack.dt, delay, physics_step
        self.slip = slip or (lambda t: np.zeros(4))
        self.planner.reset(np.zeros(4), home, np.zeros(3))
        self.localisation, self.wheel_velocity_noise = localisation, wheel_velocity_noise
        self._rng = np.random.default_rng(seed)
        self._odometry = np.zeros(3)
        self._last_wheels = np.zeros(4)
        self.last_slip = np.zeros(4)
        self.traction = TractionEstimator(p.half_wheelbase + p.half_track) if estimate_traction else None
        self._last_base = np.zeros(3)
        self._pending: list[tuple[float, np.ndarray]] = []
        self._applied = np.zeros(10)
        self._applied_integral = np.zeros(10)
        self.time = 0.0
        self._tracking = False

    def _track(self, state: ActuatorState, reference: ActuatorReference) -> Tracked:
        """One period of the stack's tracking; the first starts it at the state measured then, as arming does."""
        if not self._tracking:
            self.stack.start_tracking(state.position, state.velocity, fresh=True)
            self._tracking = True
        return self.stack.track(state, reference, self.dt)

    def _measured(self) -> ActuatorState:
        s = self.plant.state
        wheel_rate = s.wheel_rate
        if self.wheel_velocity_noise > 0:
            wheel_rate = wheel_rate + self._rng.normal(0.0, self.wheel_velocity_noise, 4)
        return ActuatorState(np.concatenate([s.wheel_angle, s.q]), np.concatenate([wheel_rate, s.q_dot]))

    def _base_estimate(self) -> np.ndarray:
        """The platform pose the planner is given (see ``localisation``)."""
        s = self.plant.state
        if self.localisation == "external":
            return s.base_pose
        self._odometry = integrate_wheel_increments(self._odometry, s.wheel_angle - self._last_wheels,
                                                    self.kinematics.mecanum)
        self._last_wheels = s.wheel_angle.copy()
        return self._odometry

    def _advance_plant(self, until: float) -> None:
        while self.time < until - 1e-12:
            while self._pending and self._pending[0][0] <= self.time + 1e-12:
                self._applied = self._pending.pop(0)[1]
            step = min(self.physics_step, until - self.time)
            if self._pending:
                step = min(step, max(self._pending[0][0] - self.time, 1e-6))
            self.last_slip = self.slip(self.time)
            self.plant.step(self._applied, step, self.last_slip)
            self._applied_integral += self._applied * step
            self.time += step

    def _traction(self, base: np.ndarray, wheel_rates: np.ndarray) -> float:
        """The traction estimate after this period's motion (1 without an estimator)."""
        if self.traction is None:
            return 1.0
        (x0, y0, yaw0), (x, y, yaw) = self._last_base.tolist(), base.tolist()
        c, s = np.cos(yaw0), np.sin(yaw0)
        dx, dy, dt = x - x0, y - y0, self.dt
        moved = [(c * dx + s * dy) / dt, (-s * dx + c * dy) / dt, wrap_angle(yaw - yaw0) / dt]
        self._last_base = base.copy()
        return self.traction.update(moved, self.kinematics.mecanum.body_twist(wheel_rates), self.dt)

    def control_step(self, log: LoopLog, started: float | None = None) -> None:
        """One control period: plan, control from the measured state, send with ``delay``, integrate.
        ``started``: the ``time.perf_counter()`` at which this period's work began, if before this call."""
        entered = time.perf_counter()
        s = self.plant.state
        base = self._base_estimate()
        state = self._measured()
        traction = self._traction(base, state.velocity[:4])
        t0 = time.perf_counter()
        status = self.planner.step(self.dt, measured=(base, s.q), traction=traction)
        t1 = time.perf_counter()
        reference = ActuatorReference(self.planner.position, self.planner.velocity, self.planner.acceleration)
        out = self._track(state, reference)
        torque = out.torque
        t2 = time.perf_counter()
        self._pending.append((self.time + self.delay, torque))
        log.time.append(self.time)
        log.tcp_true.append(self.plant.tcp_position())
        log.tcp_reference.append(self.kinematics.tcp_pose_unchecked(self.planner.base_pose,
                                                                    self.planner.position[N_WHEELS:]).translation)
        log.base_true.append(s.base_pose.copy())
        log.torque.append(torque)
        log.feedforward.append(out.feedforward)
        log.feedback.append(out.feedback)
        log.joint_error.append(state.position - reference.position)
        log.state.append(status.state)
        log.position.append(state.position)
        log.velocity.append(state.velocity)
        log.reference_velocity.append(reference.velocity)
        log.base_estimate.append(base.copy())
        log.slip.append(self.last_slip)
        log.traction.append(traction)
        t3 = time.perf_counter()
        self._advance_plant(self.time + self.dt)
        log.compute_time.append((0.0 if started is None else entered - started, t0 - entered, t1 - t0, t2 - t1,
                                 t3 - t2, time.perf_counter() - t3))

    def track(self, reference: Callable[[float], ActuatorReference], duration: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Follow ``reference(t)`` for ``duration`` s with the controller; returns (times, arm positions, the mean
        arm torque over each period) at the control rate, as the fake drives report them."""
        times, positions, torques = [], [], []
        t0 = self.time
        while self.time - t0 < duration:
            torque = self._track(self._measured(), reference(self.time - t0)).torque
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

    def follow(self, trajectory: WholeBodyTrajectory, duration: float | None = None, log: LoopLog | None = None,
               progress: Callable[[float], None] | None = None) -> LoopLog:
        """Track ``trajectory`` (time measured from now) for ``duration`` s (default: the trajectory's);
        ``progress(seconds done)`` is called once per simulated second."""
        log = log or LoopLog()
        start = self.time
        end = start + (trajectory.duration if duration is None else duration)
        next_report = start + 1.0
        while self.time < end - 1e-9:
            started = time.perf_counter()
            sample = trajectory.sample(self.time - start)
            self.planner.track(sample)
            log.tcp_desired.append(sample.tcp_position)
            log.base_desired.append(sample.base_pose)
            self.control_step(log, started)
            if progress is not None and self.time >= next_report:
                progress(self.time - start)
                next_report += 1.0
        return log


def fake_hardware_plant() -> PlantParameters:
    """The fake hardware's true robot, as config/fake_hardware.yaml gives it to the node: a payload and joint
    friction the nominal model lacks."""
    p = true_robot()
    return PlantParameters(payload_mass=float(p["payload_mass"]), payload_com=np.array(p["payload_com"], dtype=float),
                           arm_viscous_friction=np.array(p["arm_viscous_friction"], dtype=float),
                           arm_coulomb_friction=np.array(p["arm_coulomb_friction"], dtype=float))
