"""Two robots on one ROS domain, each stack under its own namespace (issue 12, item 6): a goal sent to one
moves that robot alone, and each node still gets its own config sections under a namespace."""
from __future__ import annotations

import os
import time

import numpy as np
import pinocchio as pin
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.activation import MANAGED, activate_in_order, lifecycle_state
from mobmanip_ros.ros.graph import RosGraph
from mobmanip_ros.ros.launcher import STACK, NodeProcesses, stack_commands, unique_stack_channels

pytestmark = pytest.mark.live

ROBOTS = ("/r1", "/r2")
NODE_CONFIGS = ("fake_hardware.yaml", "hybrid_controller.yaml", "task_arbitration.yaml", "sim.yaml", "stack.yaml",
                "robot_params.yaml")


def test_every_config_section_applies_in_any_namespace() -> None:
    """rcl matches a plain ``name:`` key only to the node in the root namespace; ``/**/name`` to any."""
    for name in NODE_CONFIGS:
        for key in yaml.safe_load(config_file(name).read_text()):
            assert key == "/**" or (key.startswith("/**/") and key[4:] in STACK), (name, key)


def test_two_namespaced_stacks_on_one_domain_do_not_hear_each_other(tmp_path) -> None:
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    with RosGraph([]) as g:
        tracking: dict[str, bool] = {}
        for ns in ROBOTS:
            g.probe.record(topics.resolved(topics.GROUND_TRUTH_TCP, ns), PoseStamped)
            g.probe.record(topics.resolved(topics.STATUS, ns), DiagnosticArray)
            g.probe.create_subscription(Bool, topics.resolved(topics.TRACKING, ns),
                                        lambda m, ns=ns: tracking.__setitem__(ns, m.data), latched)
        # Two stacks at 250 Hz would need two of this machine's two cores: both run config/sim.yaml's 100 Hz
        # and softened gains under the stack's own settings (what is tested here is the names, not the rate).
        commands = [c for ns in ROBOTS for c in stack_commands(
            overrides={"can_interface": "unix", **unique_stack_channels()}, namespace=ns,
            stack_params=("sim.yaml", "stack.yaml"))]
        # One NodeProcesses per robot: the launcher names its children by node, and both robots have the same.
        env = {**os.environ, "ROS_DOMAIN_ID": str(g.domain_id)}
        first, second = commands[:len(STACK)], commands[len(STACK):]
        logs = [tmp_path / ns.strip("/") for ns in ROBOTS]
        for folder in logs:
            folder.mkdir()
        with NodeProcesses(first, env, str(logs[0])) as p1, NodeProcesses(second, env, str(logs[1])) as p2:
            def truth(ns: str) -> np.ndarray | None:
                msg = g.probe.latest(topics.resolved(topics.GROUND_TRUTH_TCP, ns))
                return None if msg is None else conversions.se3_from_pose(msg.pose).translation

            def assert_alive(processes: NodeProcesses) -> None:
                assert not processes.dead(), processes.dead()

            def ready() -> bool:
                assert not p1.dead() and not p2.dead(), (p1.dead(), p2.dead())
                return all(tracking.get(ns) for ns in ROBOTS) and all(truth(ns) is not None for ns in ROBOTS)
            for ns, processes in zip(ROBOTS, (p1, p2), strict=True):
                activate_in_order(g.probe.call, [f"{ns}/{n}" for n in MANAGED],
                                  check=lambda processes=processes: assert_alive(processes))
            try:
                g.wait_for(ready, 20.0, "both robots tracking")
            except AssertionError:
                # A stall of this VM at start-up trips a drive's watchdog, latches a fault and deactivates the
                # controller (test_stack_processes says more): recover as an operator would, once, and say so.
                for ns in ROBOTS:
                    if lifecycle_state(g.probe.call, f"{ns}/hybrid_controller") == "inactive":
                        print(f"{ns} not tracking after 20 s: activating its controller again")
                        activate_in_order(g.probe.call, [f"{ns}/hybrid_controller"])
                g.wait_for(ready, 40.0, "both robots tracking after activating again")
            start = {ns: truth(ns) for ns in ROBOTS}
            pose = conversions.se3_from_pose(g.probe.latest(topics.resolved(topics.GROUND_TRUTH_TCP, "/r1")).pose)
            goal = start["/r1"] + np.array([0.0, 0.15, -0.1])
            publisher = g.probe.create_publisher(PoseStamped, topics.resolved(topics.GOAL, "/r1"), 10)
            time.sleep(0.5)
            publisher.publish(conversions.pose_stamped("odom", g.probe.get_clock().now().to_msg(),
                                                       pin.SE3(pose.rotation, goal)))
            g.wait_for(lambda: np.linalg.norm(truth("/r1") - goal) < 0.005, 30.0, "robot 1 at its goal")
            time.sleep(0.5)
            # Robot 2 never had a goal: its planner stayed idle and its TCP did not go towards robot 1's goal
            # (0.18 m away; a few mm of sag are its hold under this doubled load, not cross-talk).
            states = {diagnostics.value(a.status[0], "state")
                      for _, a in g.probe.messages[topics.resolved(topics.STATUS, "/r2")]}
            assert states == {"idle"}, states
            assert np.linalg.norm(truth("/r2") - start["/r2"]) < 0.02, "robot 2 moved"
