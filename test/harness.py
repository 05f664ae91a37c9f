"""Test-only helpers on top of ``mobmanip_ros.ros.graph``: the sim composition, a stand-in controller on a
virtual bus, and a reference publisher that plays a profile instead of the planner."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import can
import numpy as np
from home import HOME
from lifecycle_msgs.msg import Transition
from rclpy.duration import Duration
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.hardware.feedback import FeedbackTracker, JointSample
from mobmanip_ros.hardware.protocol import AxisState, CanSimpleCodec, ControlMode
from mobmanip_ros.nodes.sim import STACK
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions
from mobmanip_ros.ros.activation import change_state
from mobmanip_ros.ros.graph import RosGraph, params_from_file

__all__ = ["HOME", "BusDriver", "ReferenceFeed", "RosGraph", "activate", "deactivate", "sim_graph",
           "wheel_twist_tracker"]

Profile = Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]]


def sim_graph(stack=STACK, per_node: dict[str, dict] | None = None, **overrides) -> RosGraph:
    """The nodes of ``stack`` composed as ``sim`` composes them (config/sim.yaml), with ``overrides`` for all."""
    common, sections = params_from_file(str(config_file("sim.yaml")))
    common.update(overrides)
    for name, values in (per_node or {}).items():
        sections.setdefault(name, {}).update(values)
    return RosGraph(list(stack), common, sections)


def activate(g: RosGraph, node: str = "/hybrid_controller") -> bool:
    """The lifecycle transition over the node's service, as ``ros2 lifecycle set <node> activate`` asks it."""
    return change_state(g.probe.call, node, Transition.TRANSITION_ACTIVATE)


def deactivate(g: RosGraph, node: str = "/hybrid_controller") -> bool:
    return change_state(g.probe.call, node, Transition.TRANSITION_DEACTIVATE)


class ReferenceFeed:
    """Publishes /whole_body/reference from the probe, ``profile(t)`` = (positions, velocities, accelerations) of
    the 10 actuators with t in s since ``play``, at ``rate`` Hz from its own thread, while playing."""

    def __init__(self, g: RosGraph, names: tuple[str, ...], profile: Profile, rate: float = 100.0) -> None:
        self._g, self._names, self._profile, self._period = g, names, profile, 1.0 / rate
        self.stamp_offset = 0.0     # s added to each message's stamp (a clock that is behind or ahead)
        self.lead = 0.0             # s: each point is profile(t + lead), sent with time_from_start = lead
        self._publisher = g.probe.create_publisher(JointTrajectory, "/whole_body/reference", 10)
        self._playing = threading.Event()
        self._stop = threading.Event()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def play(self, profile: Profile | None = None) -> None:
        """Start (or restart, with a new profile) from t = 0."""
        self._profile = profile or self._profile
        self._t0 = time.monotonic()
        self._playing.set()

    def pause(self) -> None:
        self._playing.clear()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            if self._playing.is_set():
                position, velocity, acceleration = self._profile(time.monotonic() - self._t0 + self.lead)
                stamp = (self._g.probe.get_clock().now() + Duration(nanoseconds=int(1e9 * self.stamp_offset))).to_msg()
                self._publisher.publish(conversions.trajectory_point_reference(
                    stamp, self._names, position, velocity, acceleration, self.lead))


class BusDriver:
    """Test stand-in for a controller on one virtual bus: enables the drives, then sends
    ``control(t, sample)`` joint torques (N*m) every period from its own thread (sample: latest feedback or None);
    with ``velocity_mode`` the drives close their velocity loops and ``control`` gives joint velocities (rad/s)."""

    def __init__(self, channel: str, drives: tuple, control: Callable[[float, JointSample | None], np.ndarray],
                 rate: float = 250.0, velocity_mode: bool = False) -> None:
        self.velocity_mode = velocity_mode
        self.codec = CanSimpleCodec()
        self.drives = drives
        self.tracker = FeedbackTracker(drives, self.codec)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.control, self.period = control, 1.0 / rate
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def send(self, frame: tuple[int, bytes]) -> None:
        self.bus.send(can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False))

    def __enter__(self) -> BusDriver:
        for d in self.drives:
            self.send(self.codec.encode_controller_mode(
                d.node_id, ControlMode.VELOCITY_CONTROL if self.velocity_mode else ControlMode.TORQUE_CONTROL))
            self.send(self.codec.encode_axis_state(d.node_id, AxisState.CLOSED_LOOP_CONTROL))
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def _run(self) -> None:
        sample = None
        next_tick = time.monotonic()
        while not self._stop.is_set():
            while (msg := self.bus.recv(timeout=0.0)) is not None:
                if self.tracker.ingest(msg.arbitration_id, bytes(msg.data), msg.timestamp):
                    sample = self.tracker.take_sample()
            commands = self.control(time.monotonic() - self.t0, sample)
            for d, command in zip(self.drives, commands, strict=True):
                self.send(self.codec.encode_velocity(d.node_id, d.motor_turns(float(command))) if self.velocity_mode
                          else self.codec.encode_torque(d.node_id, d.motor_torque(float(command))))
            next_tick += self.period
            time.sleep(max(0.0, next_tick - time.monotonic()))

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for d in self.drives:
            self.send(self.codec.encode_axis_state(d.node_id, AxisState.IDLE))
        self.bus.shutdown()


def wheel_twist_tracker(mecanum: MecanumKinematics, twist_of_time: Callable[[float], np.ndarray],
                        gain: float = 3.0) -> Callable[[float, JointSample | None], np.ndarray]:
    """A wheel-rate P controller following a body-twist profile (for BusDriver on the wheel bus)."""
    def control(t: float, sample: JointSample | None) -> np.ndarray:
        rates = np.zeros(4) if sample is None else sample.velocity
        return gain * (mecanum.wheel_rates(twist_of_time(t)) - rates)
    return control
