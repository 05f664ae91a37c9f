"""``ros2 run mobmanip_ros mission``: the README's main job, a simulated mission on the fake hardware.

Starts the whole stack in this process (``sim``'s composition, config/sim.yaml),
sends the goals of config/mission.yaml to /goal_pose one after the other,
waits for each to be reached and held, and prints a summary per goal: time to
settle, final TCP error against the fake hardware's ground truth, platform
travel and the torques used. Exit code 1 if any goal was not reached.
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from mobmanip_ros.nodes.sim import STACK
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.graph import RosGraph, params_from_file


@dataclass
class GoalResult:
    name: str
    reached: bool
    settle_time: float
    tcp_error: float          # m, true TCP vs goal at the end
    platform_travel: float    # m
    torque_rms: np.ndarray    # N m per actuator
    torque_max: np.ndarray


def arbitration_state(g: RosGraph) -> str | None:
    arr = g.probe.latest("/whole_body/status")
    return None if arr is None else diagnostics.value(arr.status[0], "state")


def run_goal(g: RosGraph, publisher, name: str, position: np.ndarray, rotation: np.ndarray, timeout: float,
             settle: float) -> GoalResult:
    fake = g.nodes["fake_hardware"]
    base0 = fake.plant.state.base_pose.copy()
    msg = conversions.pose_stamped("odom", g.probe.get_clock().now().to_msg(), pin.SE3(rotation, position))
    t0 = time.monotonic()
    publisher.publish(msg)
    reached_since, settled_at = None, None
    while time.monotonic() - t0 < timeout:
        time.sleep(0.05)
        if arbitration_state(g) == "reached" and time.monotonic() - t0 > 0.3:
            reached_since = reached_since or time.monotonic()
            if time.monotonic() - reached_since >= settle:
                settled_at = reached_since - t0
                break
        else:
            reached_since = None
    efforts = np.array([m.effort for m in g.probe.since("/effort_command", t0)]) if g.probe.since(
        "/effort_command", t0) else np.zeros((1, 10))
    return GoalResult(name, settled_at is not None, settled_at if settled_at is not None else float("nan"),
                      float(np.linalg.norm(fake.plant.tcp_pose().translation - position)),
                      float(np.linalg.norm(fake.plant.state.base_pose[:2] - base0[:2])),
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--mission", default=None, help="mission YAML (default: the package's config/mission.yaml)")
    parser.add_argument("--params-file", default=None, help="ROS params file (default: config/sim.yaml)")
    parser.add_argument("--mode", choices=("hybrid", "smc", "pid"), default=None, help="controller law")
    args = parser.parse_args(argv)
    mission = yaml.safe_load(open(args.mission or config_file("mission.yaml")))
    common, per_node = params_from_file(args.params_file or str(config_file("sim.yaml")))
    if args.mode:
        per_node.setdefault("hybrid_controller", {})["mode"] = args.mode
    print(f"mission: {len(mission['goals'])} goals on the simulated robot (fake hardware, virtual CAN, "
          f"{common.get('control_rate', 250):.0f} Hz)", flush=True)
    with RosGraph(list(STACK), common, per_node) as g:
        g.probe.record("/whole_body/status", DiagnosticArray)
        g.probe.record("/effort_command", JointState)
        publisher = g.probe.create_publisher(PoseStamped, "/goal_pose", 10)
        g.wait_for(lambda: arbitration_state(g) is not None and g.nodes["hybrid_controller"].mode == "active",
                   10.0, "the stack to come up")
        rotation = g.nodes["fake_hardware"].plant.tcp_pose().rotation
        results = []
        for goal in mission["goals"]:
            print(f"-> {goal['name']}: {goal['position']}", flush=True)
            result = run_goal(g, publisher, goal["name"], np.array(goal["position"], float), rotation,
                              float(mission["timeout"]), float(mission["settle_time"]))
            print(f"   {'reached' if result.reached else 'NOT reached'} in {result.settle_time:.2f} s, "
                  f"TCP error {1e3 * result.tcp_error:.2f} mm", flush=True)
            results.append(result)
        print_summary(results, g.nodes["hybrid_controller"].names)
    return 0 if all(r.reached for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
