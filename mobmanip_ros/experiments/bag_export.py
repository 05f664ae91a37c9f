"""An experiment run as a rosbag2 MCAP folder, stamped in simulated time (0 s = start of the run).

Topics: /joint_states (measured positions and velocities of the ten actuators, effort = applied
torque), /effort_feedforward (JointState, effort = the model's feed-forward), /tcp/desired and
/tcp/actual (geometry_msgs/PointStamped, odom), /odom (the platform's true pose, nav_msgs/Odometry)
and /platform/desired (PoseStamped).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PointStamped
from rclpy.serialization import serialize_message

from mobmanip_ros.core.trajectories import rotation_z
from mobmanip_ros.experiments.runner import CaseResult
from mobmanip_ros.recording.bag_writer import BagWriter
from mobmanip_ros.ros import conversions

TOPICS = {"/joint_states": "sensor_msgs/msg/JointState", "/effort_feedforward": "sensor_msgs/msg/JointState",
          "/tcp/desired": "geometry_msgs/msg/PointStamped", "/tcp/actual": "geometry_msgs/msg/PointStamped",
          "/odom": "nav_msgs/msg/Odometry", "/platform/desired": "geometry_msgs/msg/PoseStamped"}


def _point(stamp, xyz: np.ndarray) -> PointStamped:
    msg = PointStamped()
    msg.header.frame_id, msg.header.stamp = "odom", stamp
    msg.point.x, msg.point.y, msg.point.z = (float(v) for v in xyz)
    return msg


def write_run_bag(folder: Path, result: CaseResult, actuator_names: tuple[str, ...]) -> Path:
    """Write ``result`` as a bag folder; returns it."""
    log = result.log
    writer = BagWriter(folder)
    for topic, type_name in TOPICS.items():
        writer.add_topic(topic, type_name)
    for k, t in enumerate(log["time"]):
        stamp, ns = conversions.stamp_from_seconds(float(t)), int(round(float(t) * 1e9))
        messages = {
            "/joint_states": conversions.joint_state(stamp, actuator_names, log["position"][k], log["velocity"][k],
                                                     log["torque"][k]),
            "/effort_feedforward": conversions.joint_state(stamp, actuator_names, effort=log["feedforward"][k]),
            "/tcp/desired": _point(stamp, log["tcp_desired"][k]),
            "/tcp/actual": _point(stamp, log["tcp_true"][k]),
            "/odom": conversions.odometry("odom", "base_link", stamp, log["base_true"][k], np.zeros(3)),
            "/platform/desired": conversions.pose_stamped(
                "odom", stamp, pin.SE3(rotation_z(float(log["base_desired"][k][2])),
                                       np.array([*log["base_desired"][k][:2], 0.0]))),
        }
        for topic, msg in messages.items():
            writer.write(topic, serialize_message(msg), ns)
    return writer.close()
