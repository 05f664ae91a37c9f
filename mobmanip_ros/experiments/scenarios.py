"""The paper's §5 experiments as runnable cases: trajectory, disturbances and the controllers compared.

Every case runs the offline loop (planner, controller and the fake hardware's plant, ``sim/closed_loop``)
at the deployment's 250 Hz with 2 ms feedback-to-torque latency and the fake hardware's 4 ms physics
step. Full-length runs use the paper's times; ``short`` runs (CI) shrink every duration and slip window
by the same factor.

* ``slip``: a stadium path (0.15 m/s, half-circle turns of 1 m radius) for 300 s with slip ratio 0.8 on
  all four wheels over 50-100 s and 200-250 s, and noise on the measured hub speeds. The hybrid
  controller runs twice: with the planner's outer loop on an external localisation (true pose), from
  which the wheels' traction is estimated (``core/traction``), and on wheel odometry alone, which cannot
  see slip.
* ``arc``: the platform drives a circle of 1.5 m radius, so the TCP draws a circle in space, with random
  slip noise (|N(0, 0.1)| per wheel; Fig. 7-11).
* ``feedforward``: the TCP draws a vertical circle (0.10 m radius) while the platform creeps forward: the
  feed-forward and the sliding-mode torques side by side (Fig. 12-13).
* ``comparison``: Hybrid, plain SMC and PID on a stadium path with tight turns (0.5 m radius at 0.2 m/s:
  the large-curvature part, Fig. 14-15), same plant, limits, noise and latency; with an identified model
  (the default, ``experiments/identification.py``) the hybrid law runs on it and again on the nominal one; and
  the law as the robot runs it (config/hybrid_controller.yaml: its gains, the coupled feedback inertia and the
  surface integral), a row of its own; and the PID with the model's feed-forward (the identified one when
  there is one), the baseline a feed-forward law should be compared with.

The stadium turns enter and leave through 0.5 m clothoids: with a curvature step the yaw rate would
have to jump, which no platform with finite wheel acceleration does, and the planner's lag in the
turn (66 mm measured) would hide every difference between the control laws.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin

from mobmanip_ros.core.arbitration import PlannerParameters
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.trajectories import (
    CirclePath,
    SpeedProfile,
    StadiumPath,
    StraightPath,
    WholeBodyTrajectory,
    circle_offset,
    fixed_offset,
)
from mobmanip_ros.experiments.configuration import deployed_controller

CONTROL_RATE = 250.0     # Hz, the deployment's (config/hybrid_controller.yaml)
LATENCY = 0.002          # s, feedback to torque, separate processes on socketcan (docs/performance.md)
PHYSICS_STEP = 0.004     # s, the fake hardware's at 250 Hz (config/fake_hardware.yaml)
HUB_SPEED_NOISE = 0.05   # rad/s, std of the noise on the measured wheel speeds


@dataclass(frozen=True)
class Variant:
    """One run of an experiment: a label, the controller and where the planner's platform pose comes from."""

    label: str
    mode: str
    localisation: str = "external"
    estimate_traction: bool = False     # tell the planner the wheels' traction (external localisation only)
    model: str = "identified"           # the hybrid law's feed-forward: the identified arm (when there is one) or
                                        # the nominal one
    deployed: bool = False              # the law as config/hybrid_controller.yaml sets it, not the §5 law
    pid_feedforward: bool = False       # the PID with the model's feed-forward (identified when there is one)


@dataclass(frozen=True)
class Scenario:
    name: str
    title: str
    duration: float                                   # s, full length
    trajectory: StadiumRun | CircleRun | VerticalCircleRun     # (duration, start TCP pose) -> trajectory
    variants: tuple[Variant, ...]
    slip_ratio: float = 0.0                           # inside the windows, all wheels (Eq. 14)
    slip_windows: tuple[float, ...] = ()              # s, [start, end, ...] at full length
    slip_noise: float = 0.0                           # std of |N(0, std)| extra slip per wheel and physics step
    hub_speed_noise: float = HUB_SPEED_NOISE
    figures: tuple[str, ...] = field(default=("path", "error", "wheels", "arm"))


def _ramp(duration: float) -> float:
    return min(3.0, duration / 4)


@dataclass(frozen=True)
class StadiumRun:
    """The platform around a stadium path, the TCP held where it starts relative to the platform."""

    length: float     # m, straights
    radius: float     # m, turns
    speed: float      # m/s, cruise
    transition: float = 0.5   # m of clothoid into and out of each turn (no curvature step)

    def describe(self) -> str:
        return f"stadium {self.length:.2f} m straights, {self.radius:.2f} m turns, {self.speed:.2f} m/s"

    def __call__(self, duration: float, tcp: pin.SE3) -> WholeBodyTrajectory:
        return WholeBodyTrajectory(StadiumPath(self.length, self.radius, self.transition),
                                   SpeedProfile(self.speed, duration, _ramp(duration)),
                                   fixed_offset(tcp.translation), tcp.rotation)


@dataclass(frozen=True)
class CircleRun:
    """The platform around a circle, so the TCP draws a circle in space."""

    radius: float
    speed: float

    def describe(self) -> str:
        return f"circle {self.radius:.2f} m at {self.speed:.2f} m/s"

    def __call__(self, duration: float, tcp: pin.SE3) -> WholeBodyTrajectory:
        return WholeBodyTrajectory(CirclePath(self.radius), SpeedProfile(self.speed, duration, _ramp(duration)),
                                   fixed_offset(tcp.translation), tcp.rotation)


@dataclass(frozen=True)
class VerticalCircleRun:
    """The TCP draws a vertical circle in front of a platform creeping forward."""

    radius: float
    period: float     # s per turn
    creep: float      # m/s, platform

    def describe(self) -> str:
        return f"vertical TCP circle {self.radius:.2f} m every {self.period:.1f} s, platform at {self.creep:.3f} m/s"

    def __call__(self, duration: float, tcp: pin.SE3) -> WholeBodyTrajectory:
        ramp = _ramp(duration)
        centre = tcp.translation + np.array([0.0, 0.0, self.radius])
        return WholeBodyTrajectory(StraightPath(), SpeedProfile(self.creep, duration, ramp),
                                   circle_offset(centre, self.radius, self.period, duration, ramp), tcp.rotation)


HYBRID, SMC, PID = Variant("Hybrid", "hybrid"), Variant("SMC", "smc"), Variant("PID", "pid")
HYBRID_NOMINAL = Variant("Hybrid, nominal model", "hybrid", model="nominal")
"""The hybrid law on the nominal model, beside the identified one (run only when there is an identified model)."""
HYBRID_DEPLOYED = Variant("Hybrid, deployed (config/hybrid_controller.yaml)", "hybrid", model="nominal", deployed=True)
"""The law the robot runs, on the model its file names (none as shipped: the nominal one)."""
PID_FEEDFORWARD = Variant("PID, model feed-forward", "pid", pid_feedforward=True)
"""The PID with the hybrid law's feed-forward: the fair baseline for a hybrid law whose sliding mode, tuned, no
longer switches (K0 / Phi small: feed-forward plus a PI on s)."""

SCENARIOS: dict[str, Scenario] = {s.name: s for s in (
    Scenario("slip", "Slip rejection: ratio 0.8 on all wheels over 50-100 s and 200-250 s", 300.0,
             StadiumRun(3.0, 1.0, 0.15),
             (Variant("Hybrid, external localisation", "hybrid", "external", estimate_traction=True),
              Variant("Hybrid, wheel odometry only", "hybrid", "odometry")),
             slip_ratio=0.8, slip_windows=(50.0, 100.0, 200.0, 250.0)),
    Scenario("arc", "Arc: the TCP draws a circle in space under random slip noise 0.1", 60.0,
             CircleRun(1.5, 0.12), (HYBRID,), slip_noise=0.1),
    Scenario("feedforward", "Feed-forward and sliding-mode torque (vertical TCP circle)", 30.0,
             VerticalCircleRun(0.10, 10.0, 0.03), (HYBRID,), figures=("path", "error", "feedforward", "arm")),
    Scenario("comparison", "Hybrid vs SMC vs PID on a path with tight turns", 60.0,
             StadiumRun(2.0, 0.5, 0.2), (HYBRID, HYBRID_NOMINAL, HYBRID_DEPLOYED, SMC, PID, PID_FEEDFORWARD)),
)}


@dataclass(frozen=True)
class Case:
    """One simulation to run (picklable, for the worker processes)."""

    scenario: Scenario
    variant: Variant
    duration: float
    seed: int
    settings: ControllerSettings
    planner: PlannerParameters        # as task_arbitration is configured (``experiments.configuration``)

    @property
    def slug(self) -> str:
        nominal = "_nominal" if self.variant.model == "nominal" else ""
        deployed = "_deployed" if self.variant.deployed else ""
        feedforward = "_feedforward" if self.variant.pid_feedforward else ""
        return (f"{self.scenario.name}_{self.variant.label.split(',')[0].lower()}{nominal}{deployed}{feedforward}_"
                f"{self.variant.localisation}")


def slip_windows(scenario: Scenario, duration: float) -> tuple[float, ...]:
    """The scenario's windows scaled to a run of ``duration`` s."""
    scale = duration / scenario.duration
    return tuple(w * scale for w in scenario.slip_windows)


PID_FEEDFORWARD_KEY = "pid_feedforward"
"""``cases``' settings key of the PID + feed-forward row's gains (else it takes the PID's)."""


def cases(names: list[str], short: float | None, seed: int, settings: dict[str, ControllerSettings],
          planner: PlannerParameters, identified: bool = False) -> list[Case]:
    """The runs of the named experiments; ``short`` = the fraction of full length (None: full). Without an
    ``identified`` model every hybrid run is on the nominal one, and the nominal comparison row is left out (the
    deployed one stays: it names its own model)."""
    out = []
    for name in names:
        scenario = SCENARIOS[name]
        duration = scenario.duration * (short or 1.0)
        duration = math.ceil(duration * CONTROL_RATE) / CONTROL_RATE
        for variant in scenario.variants:
            if variant.model == "nominal" and not variant.deployed and not identified:
                continue
            key = PID_FEEDFORWARD_KEY if variant.pid_feedforward and PID_FEEDFORWARD_KEY in settings else variant.mode
            chosen = (deployed_controller() if variant.deployed
                      else settings.get(key, ControllerSettings(variant.mode)))
            if variant.mode == "pid":       # the row says whether the PID has the model, whatever file gave its gains
                chosen = replace(chosen, pid_feedforward=variant.pid_feedforward)
            out.append(Case(scenario, variant, duration, seed, chosen, planner))
    return out
