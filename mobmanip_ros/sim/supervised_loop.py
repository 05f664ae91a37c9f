"""The robot's control loop in simulated time, assembled as the nodes assemble it.

The controller is the hybrid_controller node's (``Supervisor`` over a ``DriveSet`` and the control stack, all
from the node's parameters); it drives the fake robot's ten emulated drives and plant (``sim.fake_drives``) over
their CAN frames. The planner is task_arbitration's (``control.planning``), stepped on each period's measured
sample and re-seeded on it while the controller does not track; the platform pose it closes its loop on is the
wheel odometry of the drives' encoder frames, as wheel_odometry integrates it (slip is invisible to it). One
call of ``period`` is one control period: no ROS graph, no sleeps, the same run every time.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.control.planning import PlannerFeed, planner_from_parameters
from mobmanip_ros.control.stack import stack_from_parameters
from mobmanip_ros.control.supervisor import ACTIVE, Supervisor, SupervisorSettings, TimedReference
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.models import mecanum_kinematics
from mobmanip_ros.core.odometry import integrate_wheel_increments
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.hardware.drive_set import DriveSet
from mobmanip_ros.hardware.drives import DriveLayout
from mobmanip_ros.sim.closed_loop import fake_hardware_plant
from mobmanip_ros.sim.fake_drives import FakeDrives
from mobmanip_ros.sim.plant import MobileManipulatorPlant, PlantParameters

CHANNELS = {"wheels": "can0", "arm": "can1"}
"""The DriveSet's bus names for its reports (no bus is opened)."""


@dataclass
class MissionTrace:
    """One row per control period."""

    time: list[float] = field(default_factory=list)
    tcp: list[NDArray] = field(default_factory=list)            # the true TCP position (m, odom)
    base: list[NDArray] = field(default_factory=list)           # the true platform pose (x, y, yaw)
    odometry: list[NDArray] = field(default_factory=list)       # the platform pose the planner was given
    velocity: list[NDArray] = field(default_factory=list)       # the reference's actuator rates
    mode: list[str] = field(default_factory=list)               # the supervisor's
    planner: list[str] = field(default_factory=list)            # the planner's state (idle, moving, reached)
    residual: list[float] = field(default_factory=list)         # the larger primary-task residual (Eq. 24-25)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


class SupervisedRobot:
    """Plant, drives and controller on one simulated clock (s). ``advance`` moves the plant and drives one
    control period and queues their feedback frames; ``deliver`` hands those to the controller and runs its
    cycle. Subclasses choose where the reference comes from."""

    def __init__(self, robot: RobotConfig, layout: DriveLayout, controller_parameters: Mapping[str, Any],
                 posture: NDArray | None = None, settings: SupervisorSettings | None = None,
                 plant_parameters: PlantParameters | None = None,
                 slip: Callable[[float], NDArray] | None = None) -> None:
        self.dt = 1.0 / float(controller_parameters["control_rate"])
        home = robot.arm.home_posture if posture is None else np.asarray(posture, float)
        plant = MobileManipulatorPlant(robot, plant_parameters or fake_hardware_plant(), np.zeros(3), home,
                                       max_step=self.dt)
        self.fake = FakeDrives(layout, plant, robot.effort_limits)
        self.drives = DriveSet(layout, robot, CHANNELS, self._send, self.dt)
        self.stack = stack_from_parameters(robot, controller_parameters)
        self.logs: list[tuple[str, str]] = []
        self.supervisor = Supervisor(self.stack, self.drives,
                                     settings or SupervisorSettings.from_parameters(controller_parameters),
                                     lambda level, text: self.logs.append((level, text)))
        self.slip = slip or (lambda _t: np.zeros(4))
        self.waiting: list[tuple[str, int, bytes, float]] = []    # (bus, id, data, instant) not yet ingested
        self.t = 0.0
        self.supervisor.activate(self.t)

    def _send(self, bus: str, frames: list[tuple[int, bytes]]) -> None:
        self.fake.send(bus, frames)

    def advance(self, feedback: bool = True) -> NDArray:
        """The plant and drives to the next period; the torques the drives applied over it."""
        self.t += self.dt
        torque = self.fake.advance(self.t, self.slip(self.t))
        if feedback:
            self.waiting += [(bus, can_id, data, self.t) for bus, can_id, data in self.fake.feedback(torque)]
        return torque

    def ingest(self) -> None:
        """The waiting frames to the drive set."""
        for bus, can_id, data, stamp in self.waiting:
            self.drives.ingest(bus, can_id, data, stamp)
        self.waiting = []

    def deliver(self) -> None:
        """The waiting frames to the drive set, then one controller cycle on the newest sample."""
        self.ingest()
        self.supervisor.cycle(self.t)

    def set_reference(self, reference: ActuatorReference) -> None:
        """``reference`` as the planner sends it: stamped and received now, for the next period's instant."""
        self.supervisor.set_reference(TimedReference(reference, self.t, self.t, self.t + self.dt))


class SupervisedMission(SupervisedRobot):
    """The supervised robot with task_arbitration's planner closing the loop on goals (TCP positions)."""

    def __init__(self, robot: RobotConfig, layout: DriveLayout, controller_parameters: Mapping[str, Any],
                 planner_parameters: Mapping[str, Any], **options: Any) -> None:
        super().__init__(robot, layout, controller_parameters, **options)
        posture = planner_parameters.get("posture") or robot.arm.home_posture
        self.feed = PlannerFeed(planner_from_parameters(robot, planner_parameters, np.asarray(posture, float)),
                                float(planner_parameters["resync_threshold"]))
        self.planner = self.feed.planner
        self.planner_state_age = float(planner_parameters["max_state_age"])
        self._restart = True         # the first sample, and the first fresh one after stale state
        self.mecanum = mecanum_kinematics(robot)
        self.odometry = np.zeros(3)
        self._wheels: NDArray | None = None
        self.trace = MissionTrace()

    def _measured(self) -> tuple[NDArray, NDArray] | None:
        """The drives' newest positions, if no older than task_arbitration's ``max_state_age``, and the odometry
        integrated up to them; None otherwise (after which the planner restarts from the next fresh sample)."""
        state = self.drives.state(self.t, self.planner_state_age)
        if state is None:
            self._restart = True
            return None
        position = state[0]
        if self._wheels is not None:
            self.odometry = integrate_wheel_increments(self.odometry, position[:4] - self._wheels, self.mecanum)
        self._wheels = position[:4].copy()
        return position, self.odometry.copy()

    def period(self) -> None:
        """One control period: plant and drives; the controller's cycle on the new sample with the reference the
        planner sent on the one before (it comes from the planner after the sample, as over the graph); then the
        planner's period on the new sample, its reference for the next sample's instant."""
        self.advance()
        self.ingest()
        self.supervisor.cycle(self.t)
        measured = self._measured()
        if measured is not None:
            position, base = measured
            self.feed.period(self.dt, position, base, self.supervisor.mode == ACTIVE, self._restart)
            self._restart = False
            p = self.planner
            self.set_reference(ActuatorReference(p.position, p.velocity, p.acceleration))
        self._record()

    def _record(self) -> None:
        plant = self.fake.plant
        for name, value in (("time", self.t), ("tcp", plant.tcp_position()), ("base", plant.state.base_pose.copy()),
                            ("odometry", self.odometry.copy()), ("velocity", self.planner.velocity.copy()),
                            ("mode", self.supervisor.mode), ("planner", self.planner.status.state),
                            ("residual", max(self.planner.status.primary_residual_1,
                                             self.planner.status.primary_residual_2))):
            getattr(self.trace, name).append(value)

    def send_goal(self, position: NDArray) -> None:
        """A TCP goal at ``position`` (m, odom), the tool's orientation kept, as task_arbitration takes one."""
        self.planner.set_goal(np.asarray(position, float), self.fake.plant.tcp_pose().rotation)

    def run_until(self, t_end: float) -> None:
        while self.t < t_end - 1e-9:
            self.period()

    def go_to(self, position: NDArray, timeout: float, hold: float = 1.0) -> float | None:
        """Send the TCP to ``position`` (its orientation kept) and run until the planner has said "reached" for
        ``hold`` s; the simulated seconds that took, or None if not within ``timeout``."""
        self.send_goal(position)
        start, reached_since = self.t, None
        while self.t - start < timeout:
            self.period()
            reached = self.planner.status.state == "reached"
            reached_since = (reached_since if reached_since is not None else self.t) if reached else None
            if reached_since is not None and self.t - reached_since >= hold:
                return self.t - start
        return None
