"""Helpers shared by the task_arbitration node tests (no tests of their own): a robot at rest published from
the probe, goals, the status."""
from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped, Quaternion
from harness import HOME
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.nodes.task_arbitration import TaskArbitration
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.graph import RosGraph

pytestmark = pytest.mark.live

STATUS, REFERENCE = "/whole_body/status", "/whole_body/reference"
LOCALIZATION = "/localization"


def arbitration_graph(**params: Any) -> RosGraph:
    """task_arbitration alone at 100 Hz, not waiting for a controller unless ``params`` say so (a parameter
    given as None keeps the node's default)."""
    values = {"control_rate": 100.0, "controller_tracking_topic": "", **params}
    return RosGraph([TaskArbitration], {k: v for k, v in values.items() if v is not None})


class StateFeeder:
    """Publishes from the probe, every ``period``, a robot at rest: arm at ``arm``, wheels at 0, the platform at
    ``base`` (x, y, yaw) on /odom and, if ``localization``, on /localization. ``paused`` stops it."""

    def __init__(self, g: RosGraph, robot_config, base=(0.0, 0.0, 0.0), arm=HOME, localization: bool = False,
                 period: float = 0.01) -> None:
        self.g, self.robot, self.period = g, robot_config, period
        self.base, self.arm = np.asarray(base, float), np.asarray(arm, float)
        self.topics = [("/joint_states", JointState), ("/wheel_states", JointState), ("/odom", Odometry)]
        self.topics += [(LOCALIZATION, Odometry)] if localization else []
        self.pubs = {t: g.probe.create_publisher(m, t, 10) for t, m in self.topics}
        self.paused = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @property
    def position(self) -> np.ndarray:
        """The 10 actuator positions it publishes, wheels first."""
        return np.concatenate([np.zeros(4), self.arm])

    def _run(self) -> None:
        """On a fixed schedule, like drives' feedback: the planner steps on these samples."""
        due = time.monotonic()
        while not self._stop.is_set():
            if not self.paused.is_set():
                stamp = self.g.probe.get_clock().now().to_msg()
                self.pubs["/joint_states"].publish(conversions.joint_state(stamp, self.robot.arm.joint_names,
                                                                           self.arm, np.zeros(6)))
                self.pubs["/wheel_states"].publish(conversions.joint_state(stamp, self.robot.platform.wheel_names,
                                                                           np.zeros(4), np.zeros(4)))
                odom = conversions.odometry("odom", "base_link", stamp, self.base, np.zeros(3))
                for topic, _ in self.topics[2:]:
                    self.pubs[topic].publish(odom)
            due += self.period       # late samples catch up, as a timer's do
            time.sleep(max(0.0, due - time.monotonic()))

    def __enter__(self) -> StateFeeder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


@contextmanager
def running(robot_config, feeder: dict[str, Any] | None = None, **params: Any
            ) -> Iterator[tuple[RosGraph, StateFeeder, Sender]]:
    """task_arbitration (``arbitration_graph(**params)``) fed by a ``StateFeeder(**feeder)``, the status and the
    reference recorded, after its first reference: (graph, feeder, sender)."""
    with arbitration_graph(**params) as g:
        g.probe.record(STATUS, DiagnosticArray)
        g.probe.record(REFERENCE, JointTrajectory)
        with StateFeeder(g, robot_config, **(feeder or {})) as state:
            g.wait_for(lambda: g.probe.latest(REFERENCE) is not None and status(g) is not None, 10.0,
                       "the first reference")
            yield g, state, Sender(g)


def status(g: RosGraph) -> DiagnosticStatus | None:
    arr = g.probe.latest(STATUS)
    return None if arr is None else arr.status[0]


def value(g: RosGraph, key: str) -> str | None:
    s = status(g)
    return None if s is None else diagnostics.value(s, key)


def now_stamp(g: RosGraph, offset: float = 0.0) -> Time:
    return conversions.stamp_from_seconds(g.probe.get_clock().now().nanoseconds * 1e-9 + offset)


def pose_msg(g: RosGraph, position, orientation: Quaternion | None = None, frame: str = "odom",
             stamp: Time | None = None) -> PoseStamped:
    """A goal message; its own copy of ``orientation`` (default: the identity)."""
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp = frame, now_stamp(g) if stamp is None else stamp
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(c) for c in position)
    if orientation is not None:
        o = orientation
        msg.pose.orientation = Quaternion(x=o.x, y=o.y, z=o.z, w=o.w)
    return msg


def planar_point(base, x: float, y: float, z: float) -> np.ndarray:
    """The point (x, y, z) of base_link of a platform at ``base`` (x, y, yaw), in odom."""
    c, s = np.cos(base[2]), np.sin(base[2])
    return np.array([base[0] + c * x - s * y, base[1] + s * x + c * y, z])


class Sender:
    """The probe's publishers of goals (and any other input topic), each matched with the node before use."""

    def __init__(self, g: RosGraph) -> None:
        self.g = g
        self._pubs: dict[str, Any] = {}

    def publish(self, topic: str, msg: Any) -> None:
        if topic not in self._pubs:
            pub = self._pubs[topic] = self.g.probe.create_publisher(type(msg), topic, 10)
            self.g.wait_for(lambda: pub.get_subscription_count() > 0, 5.0, f"a subscriber of {topic}")
        self._pubs[topic].publish(msg)

    def and_wait(self, topic: str, msg: Any, key: str = "rejected_goals", timeout: float = 3.0) -> DiagnosticStatus:
        """Publish ``msg`` and wait until the status's ``key`` changes; returns that status."""
        before = value(self.g, key)
        self.publish(topic, msg)
        self.g.wait_for(lambda: value(self.g, key) != before, timeout, f"status {key} to change from {before}")
        return status(self.g)


def references_since(g: RosGraph, t0: float) -> list[JointTrajectory]:
    return g.probe.since(REFERENCE, t0)


def all_finite(refs: list[JointTrajectory]) -> bool:
    return all(np.isfinite(np.concatenate([r.points[0].positions, r.points[0].velocities,
                                           r.points[0].accelerations])).all() for r in refs)
