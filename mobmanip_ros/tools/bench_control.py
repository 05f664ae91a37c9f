"""``ros2 run mobmanip_ros mobmanip_bench_control``: figures of the control path (a benchmark, not a test).

1. Compute per cycle (median, p99, max) of the planner and of each control law, offline (``bench_hot_paths``).
2. The composed loop (every node in one process, virtual CAN): achieved control rate and deadline
   misses (controller cycles more than 1.5 periods apart) at 100, 250 and 500 Hz.
3. Tracking of Hybrid vs SMC vs PID on the same goal sequence, the same plant (the fake hardware's
   true robot) and the same 2 ms loop latency, offline: TCP error against the reference, final error.
4. Resident memory of the ``sim`` process and of each node run alone.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from mobmanip_ros.control.stack import build_control_stack
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.nodes.sim import STACK
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, topics
from mobmanip_ros.ros.graph import RosGraph, params_from_file
from mobmanip_ros.sim.closed_loop import OfflineLoop, fake_hardware_plant
from mobmanip_ros.tools import bench_hot_paths

GOALS = [np.array([2.29, 0.13, 0.74]), np.array([2.30, 0.90, 0.95]), np.array([2.20, 0.80, 0.80])]


def compute_per_cycle() -> None:
    print("1. compute per cycle (offline, a 2.3 m whole-body motion then goals within reach; bench_hot_paths)")
    print(f"   {'us per call':14s} {'calls':>6s} {'median':>9s} {'p99':>9s} {'max':>9s}")
    for name, seconds in bench_hot_paths.measure(4000).items():
        print("   " + bench_hot_paths.summary(name, seconds))


def composed_loop(rates: list[float], seconds: float) -> None:
    print(f"\n2. composed loop, every node in one process ({seconds:.0f} s each, a 1.5 m goal)")
    print(f"   {'rate Hz':>8} {'achieved Hz':>11} {'misses %':>9} {'worst gap ms':>12}")
    for rate in rates:
        common, per_node = params_from_file(str(config_file("sim.yaml")),
                                            {"control_rate": rate, "physics_step": min(0.005, 1.0 / rate)})
        g = RosGraph(list(STACK), common, per_node)
        try:
            g.__enter__()
        except ValueError as exc:      # the bus-load rule refuses this rate
            print(f"   {rate:8.0f}  refused: {exc}")
            continue
        try:
            g.probe.record("/effort_command", JointState)
            time.sleep(2.0)
            pub = g.probe.create_publisher(PoseStamped, topics.resolved(topics.GOAL), 10)
            time.sleep(0.3)
            rotation = g.nodes["fake_hardware"].plant.tcp_pose().rotation
            pub.publish(conversions.pose_stamped("odom", g.probe.get_clock().now().to_msg(),
                                                 pin.SE3(rotation, GOALS[0])))
            t0 = time.monotonic()
            time.sleep(seconds)
            stamps = np.array([t for t, _ in g.probe.messages["/effort_command"] if t >= t0])
        finally:
            g.__exit__(None, None, None)
        gaps = np.diff(stamps)
        print(f"   {rate:8.0f} {stamps.size / seconds:11.1f} {100 * np.mean(gaps > 1.5 / rate):9.1f} "
              f"{1e3 * gaps.max():12.1f}")


def tracking_comparison(robot) -> None:
    print("\n3. tracking on the same goals, plant and 2 ms latency at 250 Hz (offline, paper gains)")
    print(f"   {'law':6s} {'RMS |TCP-ref| mm':>17} {'max mm':>8} {'final err mm':>12} {'time s':>7} {'RMS torque':>11}")
    for mode in ("hybrid", "smc", "pid"):
        stack = build_control_stack(robot, ControllerSettings(mode))
        log = OfflineLoop(robot, stack, fake_hardware_plant()).run(GOALS, duration_per_goal=25.0).arrays()
        err = np.linalg.norm(log["tcp_true"] - log["tcp_reference"], axis=1) * 1e3
        final = np.linalg.norm(log["tcp_true"][-1] - GOALS[-1]) * 1e3
        print(f"   {mode:6s} {np.sqrt(np.mean(err**2)):17.2f} {err.max():8.2f} {final:12.2f} "
              f"{log['time'][-1]:7.1f} {np.sqrt(np.mean(log['torque']**2)):11.2f}")


def rss_mb(args: list[str], seconds: float = 4.0) -> float:
    proc = subprocess.Popen([sys.executable, "-m", *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(seconds)
    try:
        with open(f"/proc/{proc.pid}/status") as f:
            rss = next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return rss / 1024.0


def memory() -> None:
    print("\n4. resident memory (VmRSS after 4 s)")
    virtual = ["--ros-args", "-p", "can_interface:=virtual", "-p", "wheel_bus_channel:=w", "-p",
               "arm_bus_channel:=a"]
    print(f"   sim (all nodes)    {rss_mb(['mobmanip_ros.nodes.sim']):7.1f} MB")
    for node in ("fake_hardware", "wheel_odometry", "arm_joint_state", "task_arbitration", "hybrid_controller"):
        print(f"   {node:18s} {rss_mb([f'mobmanip_ros.nodes.{node}', *virtual]):7.1f} MB")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=8.0, help="length of each composed-loop run (s)")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    robot = load_robot_config(config_file("robot.yaml"))
    compute_per_cycle()
    composed_loop([100.0, 250.0, 500.0], args.seconds)
    tracking_comparison(robot)
    memory()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
