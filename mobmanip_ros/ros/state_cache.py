"""Latest measured state from /joint_states, /wheel_states, /odom and an optional external localisation,
with message ages.

task_arbitration needs: the newest measurement of every
actuator in the robot's order, and how old it is (monotonic receive time), so
they can refuse to act on stale data. A message that is not a measurement
(a name missing, NaN or inf, a value beyond ``MAX_COORDINATE``, an orientation
that is not a unit quaternion) is dropped and counted in ``malformed``; the
previous value stays and ages.
"""
from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mobmanip_ros.core.arbitration import MAX_COORDINATE
from mobmanip_ros.ros import topics
from mobmanip_ros.ros.conversions import ordered, planar_pose, planar_twist

QUATERNION_NORM_TOLERANCE = 1e-2
"""Largest | |q|^2 - 1 | of an accepted orientation: tf2's BufferCore refuses a transform beyond the same."""

Guard = Callable[[str, Callable[[Any], None]], Callable[[Any], None]]
"""Wraps a subscription callback (name, callback) -> callback, e.g. to catch and count its exceptions."""


@dataclass
class Timed:
    value: object = None
    received: float = float("-inf")

    def age(self, now: float) -> float:
        return now - self.received


def plausible(*arrays: np.ndarray) -> bool:
    """Every value finite and within ``MAX_COORDINATE`` (element-wise comparisons: nothing can overflow)."""
    return all(bool((np.abs(a) <= MAX_COORDINATE).all()) for a in arrays)     # NaN compares False


def unit_quaternion(q: Quaternion) -> bool:
    """``q`` is a unit quaternion (within ``QUATERNION_NORM_TOLERANCE``)."""
    components = (q.x, q.y, q.z, q.w)
    # |component| <= 1 for a unit quaternion: checked first, so the square cannot overflow (NaN compares False).
    return (all(abs(c) <= 1.0 + QUATERNION_NORM_TOLERANCE for c in components)
            and abs(sum(c * c for c in components) - 1.0) <= QUATERNION_NORM_TOLERANCE)


class StateCache:
    """Subscribes the state topics on ``node`` and keeps the newest values in actuator order. ``guard``, if
    given, wraps every subscription callback (the node's exception guard); ``on_arm``, if given, runs after
    each arm measurement is stored (a consumer whose cycle follows the arm's samples)."""

    def __init__(self, node: Node, wheel_names: tuple[str, ...], arm_names: tuple[str, ...],
                 with_odometry: bool = False, localization_topic: str = "", guard: Guard | None = None,
                 on_arm: Callable[[], None] | None = None) -> None:
        self.wheel_names, self.arm_names = wheel_names, arm_names
        self._on_arm_sample = on_arm
        self.arm = Timed()      # (position, velocity) arrays
        self.wheels = Timed()
        self.odom = Timed()     # (x, y, yaw)
        self.odom_twist = np.zeros(3)      # body (v_x, v_y, omega) of the wheel odometry, with ``odom``
        self.localization = Timed()        # ((x, y, yaw), body twist) of the external localisation
        self.malformed = 0

        def wrap(name: str, callback: Callable[[Any], None]) -> Callable[[Any], None]:
            return callback if guard is None else guard(name, callback)

        node.create_subscription(JointState, topics.JOINT_STATES, wrap(topics.JOINT_STATES, self._on_arm), 10)
        node.create_subscription(JointState, topics.WHEEL_STATES, wrap(topics.WHEEL_STATES, self._on_wheels), 10)
        if with_odometry:
            node.create_subscription(Odometry, topics.ODOM, wrap(topics.ODOM, self._on_odom), 10)
        if localization_topic:
            node.create_subscription(Odometry, localization_topic,
                                     wrap(localization_topic, self._on_localization), 10)

    def _joint_state(self, msg: JointState, names: tuple[str, ...], slot: Timed) -> bool:
        """Store a measurement; False (counted) if it is none."""
        position = ordered(msg.name, msg.position, names)
        velocity = ordered(msg.name, msg.velocity, names)
        if position is None or velocity is None or not plausible(position, velocity):
            self.malformed += 1
            return False
        slot.value, slot.received = (position, velocity), time.monotonic()
        return True

    def _on_arm(self, msg: JointState) -> None:
        if self._joint_state(msg, self.arm_names, self.arm) and self._on_arm_sample is not None:
            self._on_arm_sample()

    def _on_wheels(self, msg: JointState) -> None:
        self._joint_state(msg, self.wheel_names, self.wheels)

    def _planar(self, msg: Odometry) -> tuple[np.ndarray, np.ndarray] | None:
        """(pose, twist) of an Odometry message, or None (counted) if it is not a measurement."""
        p, t = msg.pose.pose.position, msg.twist.twist
        # Plain floats, not arrays: a 250 Hz stream's check costs a third of numpy's here.
        values = (p.x, p.y, p.z, t.linear.x, t.linear.y, t.angular.z)
        if not (unit_quaternion(msg.pose.pose.orientation) and all(abs(v) <= MAX_COORDINATE for v in values)):
            self.malformed += 1
            return None
        return planar_pose(msg), planar_twist(msg)

    def _on_odom(self, msg: Odometry) -> None:
        planar = self._planar(msg)
        if planar is not None:
            (self.odom.value, self.odom_twist), self.odom.received = planar, time.monotonic()

    def _on_localization(self, msg: Odometry) -> None:
        planar = self._planar(msg)
        if planar is not None:
            self.localization.value, self.localization.received = planar, time.monotonic()

    def oldest_age(self, now: float, with_odometry: bool = False, with_localization: bool = False) -> float:
        ages = [self.arm.age(now), self.wheels.age(now)] + ([self.odom.age(now)] if with_odometry else [])
        return max(ages + ([self.localization.age(now)] if with_localization else []))

    def actuators(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(positions, velocities) of the 10 actuators, wheels first; None until both topics arrived."""
        if self.arm.value is None or self.wheels.value is None:
            return None
        (qa, va), (qw, vw) = self.arm.value, self.wheels.value
        return np.concatenate([qw, qa]), np.concatenate([vw, va])
