"""``sim``: fake_hardware and every node of the stack in one process over python-can's virtual bus.

Each node keeps its own name, so ``--ros-args --params-file my.yaml`` addresses
it as it would the separate executables; the package's config/sim.yaml (virtual
buses) is applied first and the user's arguments override it.
"""
from __future__ import annotations

import sys

from mobmanip_ros.nodes.arm_joint_state import ArmJointState
from mobmanip_ros.nodes.fake_hardware import FakeHardware
from mobmanip_ros.nodes.hybrid_controller import HybridControllerNode
from mobmanip_ros.nodes.task_arbitration import TaskArbitration
from mobmanip_ros.nodes.wheel_odometry import WheelOdometry
from mobmanip_ros.resources import config_file

STACK = (FakeHardware, WheelOdometry, ArmJointState, TaskArbitration, HybridControllerNode)
"""The nodes ``sim`` composes, in start order."""


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.graph import GIL_SWITCH_INTERVAL
    from mobmanip_ros.ros.spin import spin_nodes, with_params_file
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    argv = with_params_file(sys.argv if args is None else args, str(config_file("sim.yaml")))
    raise SystemExit(spin_nodes(argv, *STACK))


if __name__ == "__main__":
    main()
