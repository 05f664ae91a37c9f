"""``wheel_odometry``: wheel drive feedback -> /wheel_states and /odom (Eq. 1-3).

The pose integrates encoder position increments along constant-twist arcs
(``core.odometry``); the twist comes from the drives' velocity estimates;
stamps are the CAN frames' timestamps. A wheel whose drive was re-baselined
(its position re-zeroed, ``FeedbackTracker``) contributes no increment to that
sample: its increment restarts from the new position instead of integrating the
jump. odom -> base_link also goes on /tf where tf2_msgs is installed (every ROS
install; not the test venv).
"""
from __future__ import annotations

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.odometry import integrate_wheel_increments
from mobmanip_ros.hardware.feedback import JointSample
from mobmanip_ros.ros import conversions, topics
from mobmanip_ros.ros.can_feedback_node import CanFeedbackNode
from mobmanip_ros.ros.parameters import ParameterSpec

try:
    from geometry_msgs.msg import TransformStamped
    from tf2_msgs.msg import TFMessage
except ImportError:  # the PyPI wheels ship no tf2_msgs
    TFMessage = None

TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
"""tf2_ros's DynamicBroadcasterQoS (what its TransformBroadcaster and listeners use for /tf)."""
MAX_INITIAL_POSE = 1e4
"""m and rad: bound of each initial_pose value (a site 10 km across; beyond it float32 consumers lose mm)."""
MAX_VARIANCE = 1e9
"""Bound of a covariance diagonal value: variances are >= 0, and 1e6 already marks an axis unobserved."""

SPECS = [
    ParameterSpec("odom_frame", "odom", "frame of the integrated pose (REP 105)"),
    ParameterSpec("base_frame", "base_link", "platform frame (REP 105)"),
    ParameterSpec("initial_pose", [0.0, 0.0, 0.0], "pose (x m, y m, yaw rad) at start and after reset",
                  -MAX_INITIAL_POSE, MAX_INITIAL_POSE, length=3),
    ParameterSpec("pose_covariance_diagonal", [1e-4, 1e-4, 1e6, 1e6, 1e6, 1e-3],
                  "diagonal of the pose covariance (x y z roll pitch yaw); huge for the unobserved axes",
                  0.0, MAX_VARIANCE, length=6),
    ParameterSpec("twist_covariance_diagonal", [1e-4, 1e-4, 1e6, 1e6, 1e6, 1e-3],
                  "diagonal of the twist covariance", 0.0, MAX_VARIANCE, length=6),
    ParameterSpec("publish_tf", True, "publish odom -> base_link on /tf when tf2_msgs is available"),
]


class WheelOdometry(CanFeedbackNode):
    NODE_NAME = "wheel_odometry"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, "wheels", SPECS, **kwargs)
        p = self.robot.platform
        self.mecanum = MecanumKinematics(p.wheel_radius, p.half_wheelbase, p.half_track)
        self.pose = np.array(self.params["initial_pose"], dtype=float)
        self._last_position: np.ndarray | None = None
        self._names = p.wheel_names
        self._wheel_states = conversions.JointStateStream(self._names)
        self._odometry = conversions.OdometryStream(self.params["odom_frame"], self.params["base_frame"],
                                                    self.params["pose_covariance_diagonal"],
                                                    self.params["twist_covariance_diagonal"])
        self._odom_pub = self.create_lifecycle_publisher(Odometry, topics.ODOM, 10)
        self._wheel_pub = self.create_lifecycle_publisher(JointState, topics.WHEEL_STATES, 10)
        self._tf_pub = (self.create_lifecycle_publisher(TFMessage, topics.TF, TF_QOS)
                        if TFMessage is not None and self.params["publish_tf"] else None)
        self.create_service(Trigger, "~/reset", self._reset)

    def on_sample(self, sample: JointSample) -> None:
        if self._last_position is not None:
            increment = np.where(sample.rebaselined, 0.0, sample.position - self._last_position)
            self.pose = integrate_wheel_increments(self.pose, increment, self.mecanum)
        self._last_position = sample.position
        if not self._odom_pub.is_activated:
            return                      # inactive: the pose follows the wheels, nothing is published
        twist = self.mecanum.body_twist(sample.velocity)
        stamp = conversions.stamp_from_seconds(sample.stamp)
        self._wheel_pub.publish(self._wheel_states.message(stamp, sample.position, sample.velocity, sample.effort))
        self._odom_pub.publish(self._odometry.message(stamp, self.pose, twist))
        if self._tf_pub is not None:
            odom_frame, base_frame = self.params["odom_frame"], self.params["base_frame"]
            tf = TransformStamped()
            tf.header.frame_id, tf.header.stamp, tf.child_frame_id = odom_frame, stamp, base_frame
            tf.transform.translation.x, tf.transform.translation.y = float(self.pose[0]), float(self.pose[1])
            tf.transform.rotation = conversions.yaw_quaternion(float(self.pose[2]))
            self._tf_pub.publish(TFMessage(transforms=[tf]))

    def _reset(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self.pose = np.array(self.params["initial_pose"], dtype=float)
        response.success, response.message = True, f"odometry reset to {self.pose.tolist()}"
        self.get_logger().info(response.message)
        return response


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, WheelOdometry))


if __name__ == "__main__":
    main()
