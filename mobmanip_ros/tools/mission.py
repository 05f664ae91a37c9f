"""``ros2 run mobmanip_ros mobmanip_mission``: the README's main job, a simulated mission on the fake hardware.

Starts the simulated robot as the robot runs it, every node its own process over the cross-process CAN
bus (``ros.launcher``, config/stack.yaml; ``--one-process`` composes them in this process instead, as
``sim --one-process`` does), sends the goals of
config/mission.yaml to whole_body/goal one after the other, waits for each to be reached and held, and prints
a summary per goal: time to settle, final TCP error against the fake hardware's ground truth, platform
travel and the torques used. Exit code 1 if any goal was not reached, 2 if a node died or the controller
latched a fault (the reason is printed).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

from mobmanip_ros.nodes.sim import STACK
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.activation import MANAGED, ActivationError, activate_in_order
from mobmanip_ros.ros.conversions import planar_pose
from mobmanip_ros.ros.graph import RosGraph, params_from_file
from mobmanip_ros.ros.launcher import NodeProcesses, stack_commands, unique_stack_channels

TRUTH_TCP, TRUTH_ODOM, TRACKING = (topics.resolved(topics.GROUND_TRUTH_TCP), topics.resolved(topics.GROUND_TRUTH_ODOM),
                                   topics.resolved(topics.TRACKING))


class NodeDied(RuntimeError):
    """A node of the stack exited during the mission."""


class ControllerFault(RuntimeError):
    """The controller latched a fault: the robot is stopped until someone activates the controller again."""


@dataclass
class GoalResult:
    name: str
    reached: bool
    settle_time: float
    tcp_error: float          # m, true TCP vs goal at the end
    platform_travel: float    # m
    torque_rms: np.ndarray    # N m per actuator
    torque_max: np.ndarray


class MissionView:
    """What the mission knows of the robot: the topics (the same in both compositions) and who is alive."""

    def __init__(self, g: RosGraph, processes: NodeProcesses | None) -> None:
        self.g, self.processes = g, processes
        for topic, kind in (("/whole_body/status", DiagnosticArray), ("/diagnostics", DiagnosticArray),
                            ("/effort_command", JointState),
                            (TRUTH_TCP, PoseStamped), (TRUTH_ODOM, Odometry)):
            g.probe.record(topic, kind)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._tracking = False
        g.probe.create_subscription(Bool, TRACKING, lambda m: setattr(self, "_tracking", m.data), latched)
        self.goals = g.probe.create_publisher(PoseStamped, topics.resolved(topics.GOAL), 10)

    def check_alive(self) -> None:
        """Raise if a node died or the controller latched a fault (a mission does not clear faults)."""
        if self.processes is not None and (dead := self.processes.dead()):
            raise NodeDied(", ".join(f"{d.name} (exit code {d.returncode})" for d in dead))
        arr = self.g.probe.latest("/diagnostics")
        for status in arr.status if arr is not None else ():
            if status.name == "hybrid_controller: control loop" and diagnostics.value(status, "mode") == "fault":
                raise ControllerFault(status.message)

    def arbitration_state(self) -> str | None:
        arr = self.g.probe.latest("/whole_body/status")
        return None if arr is None else diagnostics.value(arr.status[0], "state")

    def ready(self) -> bool:
        self.check_alive()
        return (self._tracking and self.arbitration_state() is not None
                and self.g.probe.latest(TRUTH_TCP) is not None)

    def true_tcp(self) -> pin.SE3:
        return conversions.se3_from_pose(self.g.probe.latest(TRUTH_TCP).pose)

    def true_base(self) -> np.ndarray:
        return planar_pose(self.g.probe.latest(TRUTH_ODOM))


def run_goal(view: MissionView, name: str, position: np.ndarray, rotation: np.ndarray, timeout: float,
             settle: float) -> GoalResult:
    base0 = view.true_base()
    probe = view.g.probe
    t0 = time.monotonic()
    view.goals.publish(conversions.pose_stamped("odom", probe.get_clock().now().to_msg(), pin.SE3(rotation, position)))
    reached_since, settled_at = None, None
    while time.monotonic() - t0 < timeout:
        time.sleep(0.05)
        view.check_alive()
        if view.arbitration_state() == "reached" and time.monotonic() - t0 > 0.3:
            reached_since = reached_since or time.monotonic()
            if time.monotonic() - reached_since >= settle:
                settled_at = reached_since - t0
                break
        else:
            reached_since = None
    time.sleep(0.1)        # a ground-truth sample after the settle
    efforts = np.array([m.effort for m in probe.since("/effort_command", t0)] or [np.zeros(10)])
    return GoalResult(name, settled_at is not None, settled_at if settled_at is not None else float("nan"),
                      float(np.linalg.norm(view.true_tcp().translation - position)),
                      float(np.linalg.norm(view.true_base()[:2] - base0[:2])),
                      np.sqrt(np.mean(efforts**2, axis=0)), np.abs(efforts).max(axis=0))


def print_summary(results: list[GoalResult], names: tuple[str, ...]) -> None:
    print("\nmission summary (errors against the fake hardware's ground truth)")
    print(f"{'goal':34s} {'reached':>7s} {'settle s':>8s} {'TCP err mm':>10s} {'platform m':>10s}")
    for r in results:
        print(f"{r.name:34s} {'yes' if r.reached else 'NO':>7s} {r.settle_time:8.2f} {1e3 * r.tcp_error:10.2f} "
              f"{r.platform_travel:10.3f}")
    print("\ntorques over the mission, RMS / max (N m):")
    rms = np.sqrt(np.mean([r.torque_rms**2 for r in results], axis=0))
    peak = np.max([r.torque_max for r in results], axis=0)
    for name, a, b in zip(names, rms, peak, strict=True):
        print(f"  {name:26s} {a:8.2f} / {b:8.2f}")


def start_stack(stack: ExitStack, args: argparse.Namespace) -> MissionView:
    """The robot's nodes (as processes, or composed here) and the mission's probe on their domain."""
    mode = {"hybrid_controller": {"law": args.mode}} if args.mode else {}
    if args.one_process:
        common, per_node = params_from_file(args.params_file or str(config_file("sim.yaml")))
        for name, values in mode.items():
            per_node.setdefault(name, {}).update(values)
        g = stack.enter_context(RosGraph(list(STACK), common, per_node))
        return MissionView(g, None)
    g = stack.enter_context(RosGraph([], domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0"))))
    logs = args.log_dir or stack.enter_context(tempfile.TemporaryDirectory(prefix="mission_logs_"))
    os.makedirs(logs, exist_ok=True)
    commands = stack_commands([args.params_file] if args.params_file else [],
                              {"can_interface": "unix", **unique_stack_channels()}, mode)
    processes = stack.enter_context(NodeProcesses(commands, {**os.environ, "ROS_DOMAIN_ID": str(g.domain_id)},
                                                  logs))
    print(f"mission: {len(commands)} node processes, logs in {logs}", flush=True)
    view = MissionView(g, processes)
    activate_in_order(g.probe.call, MANAGED, check=view.check_alive)     # drives first, the controller last
    return view


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mission", default=None, help="mission YAML (default: the package's config/mission.yaml)")
    parser.add_argument("--params-file", default=None, help="extra ROS params file (one-process default: "
                        "config/sim.yaml)")
    parser.add_argument("--mode", choices=("hybrid", "smc", "pid"), default=None, help="controller law")
    parser.add_argument("--one-process", action="store_true", help="compose every node in this process")
    parser.add_argument("--log-dir", default=None, help="where the node processes' output goes (default: a "
                        "temporary folder)")
    args = parser.parse_args(argv)
    mission = yaml.safe_load(Path(args.mission or config_file("mission.yaml")).read_text())
    print(f"mission: {len(mission['goals'])} goals on the simulated robot (fake hardware, "
          f"{'one process, virtual CAN' if args.one_process else 'separate processes, unix CAN'})", flush=True)
    results: list[GoalResult] = []
    try:
        with ExitStack() as stack:
            view = start_stack(stack, args)
            view.g.wait_for(view.ready, 30.0, "the stack to come up (the controller tracking)")
            rotation = view.true_tcp().rotation
            for goal in mission["goals"]:
                print(f"-> {goal['name']}: {goal['position']}", flush=True)
                result = run_goal(view, goal["name"], np.array(goal["position"], float), rotation,
                                  float(mission["timeout"]), float(mission["settle_time"]))
                print(f"   {'reached' if result.reached else 'NOT reached'} in {result.settle_time:.2f} s, "
                      f"TCP error {1e3 * result.tcp_error:.2f} mm", flush=True)
                results.append(result)
            names = tuple(view.g.probe.latest("/effort_command").name)
        print_summary(results, names)
    except NodeDied as exc:
        print(f"error: a node died during the mission: {exc}", file=sys.stderr)
        return 2
    except ControllerFault as exc:
        print(f"error: the controller stopped the robot: {exc}", file=sys.stderr)
        return 2
    except ActivationError as exc:
        print(f"error: the stack could not be activated: {exc}", file=sys.stderr)
        return 2
    return 0 if all(r.reached for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
