"""``activate [node ...]``: configure and activate the robot's managed nodes in order (``ros.activation``).

Without names: wheel_odometry, arm_joint_state, then hybrid_controller (which arms the drives). Names are
relative: ``ros2 run mobmanip_ros mobmanip_activate --ros-args -r __ns:=/robot1`` activates that robot's nodes. Exit
code 2 and one ``error:`` line when a node cannot be brought to active.
"""
from __future__ import annotations

import sys

from rclpy.utilities import remove_ros_args

from mobmanip_ros.ros.activation import MANAGED, ActivationError, ServiceCaller, activate_in_order


def main(args: list[str] | None = None) -> None:
    argv = list(sys.argv if args is None else args)
    nodes = remove_ros_args(argv)[1:] or [n for n in MANAGED if n != "fake_hardware"]
    with ServiceCaller(argv) as caller:
        try:
            activate_in_order(caller.call, nodes)
        except ActivationError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
        caller.node.get_logger().info(f"active: {', '.join(nodes)}")


if __name__ == "__main__":
    main()
