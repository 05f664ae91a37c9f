"""Run one or more nodes in one process until SIGINT/SIGTERM: the body of every executable's ``main``."""
from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from mobmanip_ros.core.errors import ConfigError


def with_params_file(argv: Sequence[str], params_file: str) -> list[str]:
    """``argv`` with ``--params-file params_file`` first, so the user's own ROS arguments override it."""
    argv = list(argv)
    return argv[:1] + ["--ros-args", "--params-file", params_file] + argv[1:]


def spin_nodes(args: Sequence[str] | None, *factories: Callable[[], Node]) -> int:
    """Init rclpy with ``args`` (default ``sys.argv``), build the nodes, spin until shutdown; exit code."""
    rclpy.init(args=list(sys.argv if args is None else args))
    executor = SingleThreadedExecutor()
    nodes: list[Node] = []
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
            executor.add_node(nodes[-1])
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        code = 2
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return code
