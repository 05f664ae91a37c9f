"""``arm_joint_state``: arm drive feedback -> /joint_states (effort from motor current by Eq. 38), while active."""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState

from mobmanip_ros.hardware.feedback import JointSample
from mobmanip_ros.ros import conversions, topics
from mobmanip_ros.ros.can_feedback_node import CanFeedbackNode


class ArmJointState(CanFeedbackNode):
    NODE_NAME = "arm_joint_state"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, "arm", [], **kwargs)
        self._joint_states = conversions.JointStateStream(self.robot.arm.joint_names)
        self._pub = self.create_lifecycle_publisher(JointState, topics.JOINT_STATES, 10)

    def on_sample(self, sample: JointSample) -> None:
        if not self._pub.is_activated:
            return
        effort = sample.effort if np.all(np.isfinite(sample.effort)) else None
        self._pub.publish(self._joint_states.message(conversions.stamp_from_seconds(sample.stamp), sample.position,
                                                     sample.velocity, effort))


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, ArmJointState))


if __name__ == "__main__":
    main()
