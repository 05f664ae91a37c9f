"""A namespaced stack on a shared ROS domain (issue 12, item 6): it takes the goals sent under its namespace
only, not the root robot's or another robot's on the same names, and each node still gets its own config
sections under a namespace."""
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
from test_diagnostics_names import groups

from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.activation import MANAGED, activate_in_order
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


def test_a_namespaced_stack_takes_its_own_goals_and_no_other_robots(tmp_path) -> None:
    """/r1's stack as processes on the domain: goals for the root namespace's robot and for /r2 (another
    robot's, on the same names under its namespace) leave it idle and in place; its own goal moves it there."""
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    ns = ROBOTS[0]
    with RosGraph([]) as g:
        tracking: list[bool] = []
        g.probe.record(topics.resolved(topics.GROUND_TRUTH_TCP, ns), PoseStamped)
        g.probe.record(topics.resolved(topics.STATUS, ns), DiagnosticArray)
        g.probe.record("/diagnostics", DiagnosticArray)
        g.probe.create_subscription(Bool, topics.resolved(topics.TRACKING, ns), lambda m: tracking.append(m.data),
                                    latched)
        # Every endpoint of the probe before the stack starts: new endpoints while it runs are discovery work
        # that can hold it up (docs/safety.md, the middleware's stall), which is not what is tested here.
        publishers = {name: g.probe.create_publisher(PoseStamped, topics.resolved(topics.GOAL, name), 10)
                      for name in ("", ROBOTS[1], ns)}
        # config/sim.yaml's 100 Hz and softened gains under the stack's own settings: what is tested is the names.
        commands = stack_commands(overrides={"can_interface": "unix", **unique_stack_channels()}, namespace=ns,
                                  stack_params=("sim.yaml", "stack.yaml"))
        env = {**os.environ, "ROS_DOMAIN_ID": str(g.domain_id)}
        with NodeProcesses(commands, env, str(tmp_path)) as processes:
            def truth() -> np.ndarray | None:
                msg = g.probe.latest(topics.resolved(topics.GROUND_TRUTH_TCP, ns))
                return None if msg is None else conversions.se3_from_pose(msg.pose).translation

            def alive() -> None:
                assert not processes.dead(), processes.dead()

            def ready() -> bool:
                alive()
                return bool(tracking) and tracking[-1] and truth() is not None
            activate_in_order(g.probe.call, [f"{ns}/{n}" for n in MANAGED], check=alive)
            g.wait_for(ready, 20.0, f"{ns} tracking")
            start = truth()
            rotation = conversions.se3_from_pose(g.probe.latest(topics.resolved(topics.GROUND_TRUTH_TCP, ns)).pose
                                                 ).rotation
            goal = start + np.array([0.0, 0.15, -0.1])

            def send(name: str) -> None:
                publishers[name].publish(conversions.pose_stamped("odom", g.probe.get_clock().now().to_msg(),
                                                                  pin.SE3(rotation, goal)))
            send("")
            send(ROBOTS[1])
            time.sleep(1.0)
            states = {diagnostics.value(a.status[0], "state")
                      for _, a in g.probe.messages[topics.resolved(topics.STATUS, ns)]}
            assert states == {"idle"}, states
            assert np.linalg.norm(truth() - start) < 0.01, "the robot moved on another robot's goal"
            send(ns)
            g.wait_for(lambda: np.linalg.norm(truth() - goal) < 0.005, 30.0, f"{ns} at its goal")
        # On the one /diagnostics every status of this robot says whose it is (use_fqn's name), in one group.
        names = {s.name for _, a in g.probe.messages["/diagnostics"] for s in a.status}
        nodes = {name.split(": ")[0] for name in names}
        assert nodes == {f"{ns}/{n}" for n in STACK}, sorted(nodes)
        assert {n: groups(n) for n in names if len(groups(n)) != 1} == {}
