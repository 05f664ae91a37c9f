"""The controller stack, built once from the robot's config: models, law, reference limiter, hold and stops.

``build_control_stack`` is the one place the stack is assembled: the hybrid_controller node (through its
parameters, ``stack_from_parameters``), the offline loop, the experiments and the tuner all get theirs from
it, so §5 and the PSO measure the assembly the robot runs. ``ControlStack.track`` is one period of tracking
(the reference limiter, then the law of §4.2, then the actuators' limits); ``hold_torque`` is the hold's
law: gravity plus a PD to a constant-deceleration stop, plus what the law's integral held (frozen).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.controller_settings import ControllerSettings, build_controller, retune
from mobmanip_ros.core.controllers import ActuatorReference, ActuatorState, Controller, saturate
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics, WheelInternalMode
from mobmanip_ros.core.identified_model import load_identified_arm
from mobmanip_ros.core.models import combined_dynamics
from mobmanip_ros.core.reference_limiter import LimitedReference, ReferenceLimiter
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.sliding_mode import minimum_boundary_layer
from mobmanip_ros.core.stopping import StoppingTrajectory, StopSample

HOLD_KP = (0.0,) * 4 + (800.0, 800.0, 500.0, 100.0, 100.0, 60.0)
"""N m/rad: the hold's stiffness per actuator (the wheels hold no position)."""
HOLD_KD = (1.0,) * 4 + (80.0, 80.0, 50.0, 10.0, 10.0, 6.0)
"""N m s/rad: the hold's damping per actuator."""
HOLD_ERROR_SPAN = 0.01
"""rad: a stiffness (hold, PID) that needs the whole effort limit for a smaller error saturates before it
corrects anything, and at 250 Hz it is unstable on the wrists long before: refused."""
HOLD_RATE_SPAN = 0.1
"""rad/s: likewise for a damping and a rate error."""


@dataclass(frozen=True)
class StackOptions:
    """What shapes the stack beyond the law's gains; the fields are hybrid_controller parameters of the same
    names (``hold_kp`` is ``hold.kp``). SI units: rad/s^2, N m/rad, N m s/rad."""

    rate: float = 250.0                                   # Hz, the control rate
    reference_wheel_acceleration_limit: float = 16.0      # twice the planner's default
    reference_joint_acceleration_limit: float = 4.0
    wheel_stop_deceleration: float = 12.0                 # 1 m/s^2 at the rim
    joint_stop_deceleration: float = 4.0
    hold_kp: tuple[float, ...] = HOLD_KP
    hold_kd: tuple[float, ...] = HOLD_KD

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> StackOptions:
        """From hybrid_controller parameters; missing keys keep the defaults."""
        names = {f.name: f.name.replace("hold_", "hold.") if f.name.startswith("hold_") else f.name
                 for f in fields(cls)}
        names["rate"] = "control_rate"
        return cls(**{field: tuple(float(x) for x in p[key]) if field.startswith("hold_") else float(p[key])
                      for field, key in names.items() if key in p})


@dataclass(frozen=True)
class Tracked:
    """One period of tracking: the torque sent (within the effort limits) and how it came about."""

    torque: NDArray[np.float64]
    feedforward: NDArray[np.float64]
    feedback: NDArray[np.float64]
    saturated: int                  # actuators clipped to their effort limit
    reference: LimitedReference     # what the law tracked, after the limiter


def sampling_problem(settings: ControllerSettings, dt: float) -> str | None:
    """Why the sliding-mode law of ``settings`` would chatter when sampled every ``dt`` s, or None."""
    if settings.mode == "pid":
        return None
    least = minimum_boundary_layer(settings.sliding, dt)
    if settings.sliding.boundary_layer < least:
        return (f"boundary_layer {settings.sliding.boundary_layer} is below {least:.3f}, the least that does not "
                f"chatter at {1 / dt:.0f} Hz with these gains")
    return None


def longest_stable_dt(settings: ControllerSettings) -> float:
    """s: the longest period the sampled sliding-mode law of ``settings`` stays stable at, 0.9 / (K0/Phi + kp)
    (its boundary-layer rate gain times dt must stay below 1); unbounded for the PID."""
    g = settings.sliding
    return float("inf") if settings.mode == "pid" else 0.9 / (g.k0 / g.boundary_layer + g.kp)


def gain_problem(settings: ControllerSettings, hold_kp: NDArray, hold_kd: NDArray, effort_limits: NDArray
                 ) -> str | None:
    """Why a set of gains is beyond what the actuators allow, or None: a stiffness over the effort limit per
    ``HOLD_ERROR_SPAN``, a damping over it per ``HOLD_RATE_SPAN`` (hold and PID), or a surface integral gain
    k_I over 4 (K0/Phi + kp)^2, which leaves the PI on s, s'' + (K0/Phi + kp) s' + k_I s = 0, with a damping
    ratio below 0.25 (the PSO's tuned hybrid has 0.43)."""
    pid = settings.pid
    for name, gains, span in (("hold.kp", hold_kp, HOLD_ERROR_SPAN), ("hold.kd", hold_kd, HOLD_RATE_SPAN),
                              ("pid.kp", pid.kp, HOLD_ERROR_SPAN), ("pid.kd", pid.kd, HOLD_RATE_SPAN)):
        over = np.flatnonzero(np.asarray(gains) * span > effort_limits)
        if over.size:
            i = int(over[0])
            return (f"{name}[{i}] = {gains[i]} needs more than actuator {i}'s effort limit "
                    f"({effort_limits[i]} N m) for {span} of error: at most {effort_limits[i] / span:g}")
    g = settings.sliding
    rate_gain = g.k0 / g.boundary_layer + g.kp
    if settings.mode != "pid" and g.integral_gain > 4.0 * rate_gain ** 2:
        return (f"smc.integral_gain {g.integral_gain} is above 4 (k0/boundary_layer + kp)^2 = "
                f"{4.0 * rate_gain ** 2:.4g} 1/s^2: the surface integral would ring (damping ratio below 0.25)")
    return None


class ControlStack:
    """The law and everything around it that decides a torque, for one robot (10 actuators: wheels A-D, then
    the arm's joints)."""

    def __init__(self, robot: RobotConfig, combined: CombinedDynamics, controller: Controller,
                 options: StackOptions, settings: ControllerSettings | None = None) -> None:
        self.robot, self.combined, self.controller, self.options = robot, combined, controller, options
        self.arm: ArmDynamics = combined.arm
        self.dt = 1.0 / options.rate
        self.wheel_mode: WheelInternalMode = combined.platform.internal_mode()
        self.effort_limits = robot.effort_limits
        pl = robot.platform
        self.velocity_limits = np.concatenate([np.full(4, pl.wheel_velocity_limit), robot.arm.velocity_limit])
        self.limiter = ReferenceLimiter(self.velocity_limits, np.concatenate([
            np.full(4, options.reference_wheel_acceleration_limit),
            np.full(6, options.reference_joint_acceleration_limit)]), self.dt)
        self.stop_deceleration = np.concatenate([np.full(4, options.wheel_stop_deceleration),
                                                 np.full(6, options.joint_stop_deceleration)])
        self.hold_kp, self.hold_kd = np.array(options.hold_kp), np.array(options.hold_kd)
        self.longest_dt = longest_stable_dt(settings) if settings is not None else float("inf")

    def start_tracking(self, position: NDArray, velocity: NDArray, fresh: bool) -> None:
        """Tracking starts at the measured state (no step): the limiter from it, the law afresh (``fresh``: a new
        arming) or resumed (after a hold: its integral keeps the payload, its rate filter restarts)."""
        self.limiter.reset(position, velocity)
        if fresh:
            self.controller.reset()
        else:
            self.controller.resume()

    def track(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> Tracked:
        """One period: the limited reference, the law's torque on it, clipped to the effort limits. ``ValueError``
        for a state or reference the law refuses."""
        limited = self.limiter.step(reference.position, reference.velocity, reference.acceleration, dt)
        out = self.controller.compute(state, ActuatorReference(limited.position, limited.velocity,
                                                               limited.acceleration), dt)
        torque, clipped = saturate(out.torque, self.effort_limits)
        return Tracked(torque, out.feedforward, out.feedback, clipped, limited)

    def stop_from(self, position: NDArray, velocity: NDArray) -> StoppingTrajectory:
        """Every safe state's stop: constant deceleration from the measured state (core/stopping.py)."""
        return StoppingTrajectory(position, velocity, self.stop_deceleration)

    def hold_torque(self, position: NDArray, velocity: NDArray, target: StopSample) -> NDArray[np.float64]:
        """Gravity plus a PD to the hold's ``target`` plus what the law's integral held when the hold began, so
        that leaving the law drops none of the payload. The wheels' PD is scaled to the inertia of the mode that
        moves only them (``WheelInternalMode``). Not yet clipped."""
        torque = self.hold_kp * (target.position - position) + self.hold_kd * (target.velocity - velocity)
        self.wheel_mode.apply_to_actuators(torque)
        torque[4:] += self.arm.gravity(position[4:])
        return torque + self.controller.held_torque(position)

    def retune(self, settings: ControllerSettings, hold_kp: NDArray, hold_kd: NDArray, armed: bool) -> None:
        """New gains in place (``ValueError`` to refuse): the law keeps its state while ``armed``."""
        problem = sampling_problem(settings, self.dt) or gain_problem(settings, hold_kp, hold_kd, self.effort_limits)
        if problem:
            raise ValueError(problem)
        if not armed:
            self.controller.reset()          # unarmed, the law holds nothing (the next arming resets it anyway)
        retune(self.controller, settings)
        self.longest_dt = longest_stable_dt(settings)
        self.hold_kp, self.hold_kd = np.array(hold_kp, dtype=float), np.array(hold_kd, dtype=float)


def build_control_stack(robot: RobotConfig, settings: ControllerSettings, options: StackOptions = StackOptions(),
                        identified_parameters: str = "") -> ControlStack:
    """The stack of ``settings`` on ``robot``'s nominal model at ``options.rate``; the hybrid law's feed-forward
    takes the identified arm of the file ``identified_parameters`` when one is named (``ConfigError`` if it
    cannot be read)."""
    combined = combined_dynamics(robot)
    identified = (load_identified_arm(identified_parameters, combined.arm, robot.arm.joint_names)
                  if identified_parameters and settings.mode == "hybrid" else None)
    return ControlStack(robot, combined, build_controller(settings, combined, robot, identified), options, settings)


def stack_from_parameters(robot: RobotConfig, p: Mapping[str, Any]) -> ControlStack:
    """The stack hybrid_controller parameters describe (a node's, or a params file's flattened section);
    ``ValueError`` for gains beyond what the actuators allow (``gain_problem``), as at run time."""
    settings, options = ControllerSettings.from_parameters(p), StackOptions.from_parameters(p)
    problem = gain_problem(settings, np.array(options.hold_kp), np.array(options.hold_kd), robot.effort_limits)
    if problem:
        raise ValueError(problem)
    return build_control_stack(robot, settings, options, str(p.get("identified_parameters", "")))
