"""``python -m mobmanip_ros.tools.bench_hot_paths``: the real-time path's cost per call (a benchmark, not a test).

Times ``WholeBodyPlanner.step`` (with a measurement, as task_arbitration and the offline loop call it) and
each control law's ``compute`` (hybrid, smc, pid) on the states of a closed-loop run (the fake hardware's
plant, 250 Hz): first a goal 2.3 m away, out of the arm's reach, so the platform and the TCP task are both
active and priority hands over; then goals within the arm's reach. Prints median, p99 and max per call in
microseconds. Issue 11 item 4's budget on this machine: planner p99 <= 300 us, hybrid law p99 <= 100 us
(a Jetson-class core is about half as fast for Python).
"""
from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from mobmanip_ros.control.stack import build_control_stack
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.resources import config_file
from mobmanip_ros.sim.closed_loop import OfflineLoop, fake_hardware_plant

FAR_GOAL = np.array([2.29, 0.13, 0.74])
"""m, odom: out of reach of the start pose (the platform must drive)."""
NEAR_OFFSETS = (np.array([-0.1, -0.15, -0.1]), np.array([0.05, 0.1, 0.08]))
"""m, from wherever the TCP is when the far goal's time is up: goals within the arm's reach."""
MODES = ("hybrid", "smc", "pid")


def summary(name: str, seconds: list[float]) -> str:
    """One line: median, p99 and max in microseconds."""
    us = np.asarray(seconds) * 1e6
    return (f"{name:14s} {us.size:6d} {np.median(us):9.1f} {np.percentile(us, 99):9.1f} {us.max():9.1f}")


def measure(calls: int) -> dict[str, list[float]]:
    """Per-call wall times (s) of the planner step and of each law, ``calls`` periods of a closed-loop run."""
    robot = load_robot_config(config_file("robot.yaml"))
    loop = OfflineLoop(robot, build_control_stack(robot, ControllerSettings("hybrid")), fake_hardware_plant())
    laws = {mode: build_control_stack(robot, ControllerSettings(mode)).controller for mode in MODES}
    times: dict[str, list[float]] = {"planner step": [], **{mode: [] for mode in MODES}}
    rotation = loop.plant.tcp_pose().rotation
    loop.planner.set_goal(FAR_GOAL, rotation)
    phases = [calls // 2, calls // 4, calls - calls // 2 - calls // 4]
    clock = time.perf_counter
    for phase, periods in enumerate(phases):
        if phase > 0:
            loop.planner.set_goal(loop.plant.tcp_pose().translation + NEAR_OFFSETS[phase - 1], rotation)
        for _ in range(periods):
            s = loop.plant.state
            measured = (s.base_pose, s.q)
            t = clock()
            loop.planner.step(loop.dt, measured=measured)
            times["planner step"].append(clock() - t)
            state = loop._measured()
            reference = ActuatorReference(loop.planner.position, loop.planner.velocity, loop.planner.acceleration)
            for mode, law in laws.items():
                t = clock()
                out = law.compute(state, reference, loop.dt)
                times[mode].append(clock() - t)
                if mode == "hybrid":
                    loop._pending.append((loop.time + loop.delay, np.clip(out.torque, -loop.effort_limits,
                                                                          loop.effort_limits)))
            loop._advance_plant(loop.time + loop.dt)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=4000, help="control periods timed (>= 2000)")
    args = parser.parse_args(argv)
    if args.calls < 2000:
        parser.error("--calls must be >= 2000 for a p99 worth reading")
    times = measure(args.calls)
    print(f"{'us per call':14s} {'calls':>6s} {'median':>9s} {'p99':>9s} {'max':>9s}")
    for name, seconds in times.items():
        print(summary(name, seconds))
    return 0


if __name__ == "__main__":
    sys.exit(main())
