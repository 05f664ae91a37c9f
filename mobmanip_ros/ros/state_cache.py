"""Latest measured state from /joint_states, /wheel_states, /odom and an optional external localisation,
with message ages.

task_arbitration needs: the newest measurement of every
actuator in the robot's order, and how old it is (monotonic receive time), so
they can refuse to act on stale data.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from mobmanip_ros.ros.conversions import ordered, planar_pose, planar_twist


@dataclass
class Timed:
    value: object = None
    received: float = float("-inf")

    def age(self, now: float) -> float:
        return now - self.received


class StateCache:
    """Subscribes the state topics on ``node`` and keeps the newest values in actuator order."""

    def __init__(self, node: Node, wheel_names: tuple[str, ...], arm_names: tuple[str, ...],
                 with_odometry: bool = False, localization_topic: str = "") -> None:
        self.wheel_names, self.arm_names = wheel_names, arm_names
        self.arm = Timed()      # (position, velocity) arrays
        self.wheels = Timed()
        self.odom = Timed()     # (x, y, yaw)
        self.odom_twist = np.zeros(3)      # body (v_x, v_y, omega) of the wheel odometry, with ``odom``
        self.localization = Timed()        # ((x, y, yaw), body twist) of the external localisation
        self.malformed = 0
        node.create_subscription(JointState, "/joint_states", self._on_arm, 10)
        node.create_subscription(JointState, "/wheel_states", self._on_wheels, 10)
        if with_odometry:
            node.create_subscription(Odometry, "/odom", self._on_odom, 10)
        if localization_topic:
            node.create_subscription(Odometry, localization_topic, self._on_localization, 10)

    def _joint_state(self, msg: JointState, names: tuple[str, ...], slot: Timed) -> None:
        position = ordered(msg.name, msg.position, names)
        velocity = ordered(msg.name, msg.velocity, names)
        if position is None or velocity is None or not (np.all(np.isfinite(position))
                                                        and np.all(np.isfinite(velocity))):
            self.malformed += 1
            return
        slot.value, slot.received = (position, velocity), time.monotonic()

    def _on_arm(self, msg: JointState) -> None:
        self._joint_state(msg, self.arm_names, self.arm)

    def _on_wheels(self, msg: JointState) -> None:
        self._joint_state(msg, self.wheel_names, self.wheels)

    def _on_odom(self, msg: Odometry) -> None:
        pose, twist = planar_pose(msg), planar_twist(msg)
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(twist))):
            self.malformed += 1
            return
        self.odom.value, self.odom_twist, self.odom.received = pose, twist, time.monotonic()

    def _on_localization(self, msg: Odometry) -> None:
        pose, twist = planar_pose(msg), planar_twist(msg)
        if not (np.all(np.isfinite(pose)) and np.all(np.isfinite(twist))):
            self.malformed += 1
            return
        self.localization.value, self.localization.received = (pose, twist), time.monotonic()

    def oldest_age(self, now: float, with_odometry: bool = False, with_localization: bool = False) -> float:
        ages = [self.arm.age(now), self.wheels.age(now)] + ([self.odom.age(now)] if with_odometry else [])
        return max(ages + ([self.localization.age(now)] if with_localization else []))

    def actuators(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(positions, velocities) of the 10 actuators, wheels first; None until both topics arrived."""
        if self.arm.value is None or self.wheels.value is None:
            return None
        (qa, va), (qw, vw) = self.arm.value, self.wheels.value
        return np.concatenate([qw, qa]), np.concatenate([vw, va])
