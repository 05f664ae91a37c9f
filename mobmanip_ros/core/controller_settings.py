"""A torque controller's law and gains, in the ``hybrid_controller`` node's parameter names.

The node, the offline loop, the experiments and the ``tune`` tool all build their controller through
``build_controller``, so a tuned file is a ROS parameters file the node loads unchanged. The names are
grouped as ROS 2 nests them (``smc.kp`` in a node, ``smc: {kp: ...}`` in a params file): ``law``, the
sliding-mode gains of Eq. 42-44 under ``smc.``, the PID's under ``pid.`` (per actuator: wheels A-D, then
arm joints 1-6; and ``pid.derivative_filter``, ``pid.feedforward`` for all).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from mobmanip_ros.core.controllers import (
    MODES,
    Controller,
    HybridController,
    ModelFeedforward,
    PidController,
    SlidingModeController,
)
from mobmanip_ros.core.coupled_inertia import CoupledInertia
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.sliding_mode import SlidingModeGains, SurfaceIntegral


@dataclass(frozen=True)
class PidGains:
    kp: tuple[float, ...] = (20.0,) * 4 + (600.0, 600.0, 400.0, 80.0, 80.0, 60.0)    # N m/rad
    ki: tuple[float, ...] = (5.0,) * 4 + (300.0, 300.0, 200.0, 40.0, 40.0, 30.0)     # N m/(rad s)
    kd: tuple[float, ...] = (2.0,) * 4 + (60.0, 60.0, 40.0, 8.0, 8.0, 6.0)           # N m s/rad
    integral_limit: tuple[float, ...] = (2.0,) * 4 + (40.0, 40.0, 30.0, 8.0, 8.0, 8.0)   # N m
    derivative_filter: float = 0.0      # s, low-pass time constant on e_dot for the K_d term; 0: none

    def scaled(self, kp: float, ki: float, kd: float) -> PidGains:
        """All actuators' gains multiplied by one factor per term (the PID tuning's search space)."""
        return replace(self, kp=tuple(kp * g for g in self.kp), ki=tuple(ki * g for g in self.ki),
                       kd=tuple(kd * g for g in self.kd))


LAW = "law"
FEEDBACK_INERTIA = "feedback_inertia"
FEEDBACK_INERTIAS = ("eq11", "coupled")
SLIDING_KEYS = {f"smc.{f.name}": f.name for f in fields(SlidingModeGains)}
PID_KEYS = {f"pid.{f.name}": f.name for f in fields(PidGains) if f.name != "derivative_filter"}
"""The PID's per-actuator gains."""
PID_DERIVATIVE_FILTER = "pid.derivative_filter"
PID_FEEDFORWARD = "pid.feedforward"
SMC_POSTURE = "smc.inertia_posture"


@dataclass(frozen=True)
class ControllerSettings:
    mode: str = "hybrid"
    sliding: SlidingModeGains = field(default_factory=SlidingModeGains)
    pid: PidGains = field(default_factory=PidGains)
    smc_inertia_posture: tuple[float, ...] = ()    # rad, where plain SMC's inertia is taken; (): robot's home
    feedback_inertia: str = "eq11"      # the hybrid law's: Eq. 11's block-diagonal, or the coupled (an extension)
    pid_feedforward: bool = False       # the PID plus the model's feed-forward (§5's "PID + feed-forward")

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"controller law must be one of {MODES}, got {self.mode!r}")
        if len(self.smc_inertia_posture) not in (0, 6):
            raise ValueError(f"smc.inertia_posture needs 6 joint angles or none, got {self.smc_inertia_posture}")
        if self.feedback_inertia not in FEEDBACK_INERTIAS:
            raise ValueError(f"feedback_inertia must be one of {FEEDBACK_INERTIAS}, got {self.feedback_inertia!r}")

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> ControllerSettings:
        """From hybrid_controller parameters (a node's, or a params file's section); missing keys keep defaults."""
        default = cls()
        sliding = replace(default.sliding, **{name: float(p[key]) for key, name in SLIDING_KEYS.items() if key in p})
        pid = replace(default.pid, **{name: tuple(float(x) for x in p[key]) for key, name in PID_KEYS.items()
                                      if key in p},
                      derivative_filter=float(p.get(PID_DERIVATIVE_FILTER, default.pid.derivative_filter)))
        posture = tuple(float(x) for x in p.get(SMC_POSTURE, default.smc_inertia_posture))
        return cls(str(p.get(LAW, default.mode)), sliding, pid, posture,
                   str(p.get(FEEDBACK_INERTIA, default.feedback_inertia)),
                   bool(p.get(PID_FEEDFORWARD, default.pid_feedforward)))

    def to_parameters(self) -> dict[str, Any]:
        """The hybrid_controller parameters that reproduce these settings."""
        out: dict[str, Any] = {LAW: self.mode}
        out.update({key: float(getattr(self.sliding, name)) for key, name in SLIDING_KEYS.items()})
        out.update({key: [float(x) for x in getattr(self.pid, name)] for key, name in PID_KEYS.items()})
        out[PID_DERIVATIVE_FILTER], out[PID_FEEDFORWARD] = float(self.pid.derivative_filter), self.pid_feedforward
        if self.smc_inertia_posture:        # left out: the robot's home posture (an empty list has no ROS type)
            out[SMC_POSTURE] = list(self.smc_inertia_posture)
        out[FEEDBACK_INERTIA] = self.feedback_inertia
        return out


def build_controller(settings: ControllerSettings, combined: CombinedDynamics, robot: RobotConfig,
                     identified_arm: ArmDynamics | None = None) -> Controller:
    """The controller ``settings`` describe, on the nominal model ``combined`` of ``robot`` (feed-forward:
    ``identified_arm`` when given)."""
    if settings.mode == "pid":
        g = settings.pid
        return PidController(*(np.array(x, dtype=float) for x in (g.kp, g.ki, g.kd, g.integral_limit)),
                             combined.platform.internal_mode(), g.derivative_filter,
                             ModelFeedforward(combined, identified_arm) if settings.pid_feedforward else None)
    integral = SurfaceIntegral(robot.effort_limits)
    if settings.mode == "smc":
        posture = np.array(settings.smc_inertia_posture if len(settings.smc_inertia_posture) else
                           robot.arm.home_posture, dtype=float)
        return SlidingModeController(np.diag(combined.mass_matrix(posture)),
                                     settings.sliding, integral, wheel_internal_mode=combined.platform.internal_mode())
    coupled = CoupledInertia(robot) if settings.feedback_inertia == "coupled" else None
    return HybridController(combined, settings.sliding, identified_arm, coupled, integral)


def retune(controller: Controller, settings: ControllerSettings) -> None:
    """Give a running ``controller`` the gains of ``settings`` in place, keeping its state (the law and the
    model stay; a PID's integral keeps its torque, the surface integral its acceleration). ``ValueError`` if
    ``settings`` is for another law."""
    if isinstance(controller, PidController) and settings.mode == "pid":
        g = settings.pid
        controller.retune(*(np.array(x, dtype=float) for x in (g.kp, g.ki, g.kd, g.integral_limit)),
                          g.derivative_filter)
    elif isinstance(controller, (HybridController, SlidingModeController)) and settings.mode != "pid":
        if (settings.sliding.error_rate_filter == 0 < controller.gains.error_rate_filter
                and controller.rate_filter.rate is not None):
            raise ValueError("error_rate_filter 0 while the law runs would step the torque by its rate gain times "
                             "the noise the filter holds back: lower it gradually, or switch it off while inactive")
        controller.integral.retune(controller.gains, settings.sliding)
        controller.gains = settings.sliding
    else:
        raise ValueError(f"cannot retune a {type(controller).__name__} with {settings.mode} settings")
