"""``sim``: the simulated robot, fake_hardware and every node of the stack.

By default each node is its own process over the cross-process CAN bus, as on the robot
(``ros.launcher``: config/<node>.yaml, then config/stack.yaml, then the user's
``--ros-args``, which every node gets). ``sim --one-process`` composes them in this process over
python-can's virtual bus with config/sim.yaml. Either way each node keeps its own name, so
``--ros-args --params-file my.yaml`` addresses it as it would the separate executables, and the user's
arguments override the package's.
"""
from __future__ import annotations

import sys
from pathlib import Path

import yaml

from mobmanip_ros.nodes.arm_joint_state import ArmJointState
from mobmanip_ros.nodes.fake_hardware import FakeHardware
from mobmanip_ros.nodes.hybrid_controller import HybridControllerNode
from mobmanip_ros.nodes.task_arbitration import TaskArbitration
from mobmanip_ros.nodes.wheel_odometry import WheelOdometry
from mobmanip_ros.resources import config_file

STACK = (FakeHardware, WheelOdometry, ArmJointState, TaskArbitration, HybridControllerNode)
"""The nodes ``sim --one-process`` composes, in start order: ``ros.launcher.STACK`` but its ``PROCESS_ONLY``
(test_launch_files.py checks the two agree)."""


ONE_PROCESS = "--one-process"


def main(args: list[str] | None = None) -> None:
    argv = list(sys.argv if args is None else args)
    if ONE_PROCESS in argv[1:]:
        argv.remove(ONE_PROCESS)
        raise SystemExit(run_one_process(argv))
    raise SystemExit(run_processes(argv[1:]))


def run_one_process(argv: list[str]) -> int:
    from mobmanip_ros.ros.graph import GIL_SWITCH_INTERVAL
    from mobmanip_ros.ros.spin import spin_nodes, with_params_file
    sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    return spin_nodes(with_params_file(argv, str(config_file("sim.yaml"))), *STACK)


def run_processes(user_args: list[str]) -> int:
    from mobmanip_ros.ros.launcher import NodeCommand, run_until_signal, stack_commands, unique_stack_channels
    if user_args and user_args[0] != "--ros-args":
        print(f"error: unexpected argument(s) {' '.join(user_args)}: node options go after --ros-args "
              f"(or {ONE_PROCESS})", file=sys.stderr)
        return 2
    for path in (b for a, b in zip(user_args, user_args[1:], strict=False) if a == "--params-file"):
        try:
            yaml.safe_load(Path(path).read_text())     # one error here, not one from every node
        except (OSError, yaml.YAMLError) as exc:
            print(f"error: params file {path}: {' '.join(str(exc).split())}", file=sys.stderr)
            return 2
    commands = stack_commands(overrides={"can_interface": "unix", **unique_stack_channels()})
    return run_until_signal([NodeCommand(c.name, c.ros_args + tuple(user_args[1:])) for c in commands],
                            user_args[1:])


if __name__ == "__main__":
    main()
