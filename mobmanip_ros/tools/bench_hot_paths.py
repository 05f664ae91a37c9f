"""``python -m mobmanip_ros.tools.bench_hot_paths``: the real-time path's cost per call (a benchmark, not a test).

Runs the robot's assembly offline (``sim.supervised_loop.SupervisedMission``: the controller's supervisor, drive
set and stack, task_arbitration's planner feed, the fake's drives and plant, all from the nodes' parameters)
on a whole-body motion: first a goal 2.3 m away, out of the arm's reach, so the platform and the TCP task are
both active and priority hands over; then goals within the arm's reach. Timed per call, from the run's own
calls: the planner's step, the supervisor's cycle (the controller loop's whole period after the frames are
in), one feedback frame into the drive set, the 250 Hz messages the nodes build (the ``conversions`` streams),
and each control law's ``compute`` (hybrid, smc, pid) on the run's states and references. Prints median, p99
and max per call in microseconds. Issue 11 item 4's budget on this machine: planner p99 <= 300 us, hybrid law
p99 <= 100 us (a Jetson-class core is about half as fast for Python).
"""
from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from mobmanip_ros.control.stack import build_control_stack
from mobmanip_ros.control.supervisor import ACTIVE
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.controllers import ActuatorReference, ActuatorState
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.nodes.task_arbitration import SPECS as PLANNER_SPECS
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions
from mobmanip_ros.ros.controller_parameters import SPECS as CONTROLLER_SPECS
from mobmanip_ros.ros.graph import deployed_parameters
from mobmanip_ros.sim.supervised_loop import SupervisedMission

FAR_GOAL = np.array([2.29, 0.13, 0.74])
"""m, odom: out of reach of the start pose (the platform must drive)."""
NEAR_OFFSETS = (np.array([-0.1, -0.15, -0.1]), np.array([0.05, 0.1, 0.08]))
"""m, from wherever the TCP is when the far goal's time is up: goals within the arm's reach."""
MODES = ("hybrid", "smc", "pid")


def summary(name: str, seconds: list[float]) -> str:
    """One line: median, p99 and max in microseconds."""
    us = np.asarray(seconds) * 1e6
    return (f"{name:22s} {us.size:6d} {np.median(us):9.1f} {np.percentile(us, 99):9.1f} {us.max():9.1f}")


def timed(times: list[float], call: Callable[..., Any]) -> Callable[..., Any]:
    """``call``, appending each call's wall time (s) to ``times``."""
    def run(*args: Any, **kwargs: Any) -> Any:
        start = time.perf_counter()
        try:
            return call(*args, **kwargs)
        finally:
            times.append(time.perf_counter() - start)
    return run


def measure(calls: int) -> dict[str, list[float]]:
    """Per-call wall times (s) of the hot paths over ``calls`` control periods of the supervised mission."""
    robot = load_robot_config(config_file("robot.yaml"))
    mission = SupervisedMission(robot, load_drive_layout(config_file("drives.yaml"), robot.actuator_names),
                                deployed_parameters("hybrid_controller", CONTROLLER_SPECS),
                                deployed_parameters("task_arbitration", PLANNER_SPECS))
    while mission.supervisor.mode != ACTIVE:
        mission.period()
    times: dict[str, list[float]] = {name: [] for name in (
        "planner step", "supervisor cycle", "feedback frame", "joint_states message", "odom message",
        "reference message", *MODES)}
    mission.planner.step = timed(times["planner step"], mission.planner.step)
    mission.supervisor.cycle = timed(times["supervisor cycle"], mission.supervisor.cycle)
    mission.drives.ingest = timed(times["feedback frame"], mission.drives.ingest)
    laws = {mode: build_control_stack(robot, ControllerSettings(mode)).controller for mode in MODES}
    streams = {"joint_states message": conversions.JointStateStream(robot.arm.joint_names),
               "odom message": conversions.OdometryStream("odom", "base_link", [1e-4] * 6, [1e-4] * 6),
               "reference message": conversions.ReferenceStream(robot.actuator_names)}
    rotation = mission.fake.plant.tcp_pose().rotation
    mission.planner.set_goal(FAR_GOAL, rotation)
    phases = [calls // 2, calls // 4, calls - calls // 2 - calls // 4]
    for phase, periods in enumerate(phases):
        if phase > 0:
            mission.planner.set_goal(mission.fake.plant.tcp_position() + NEAR_OFFSETS[phase - 1], rotation)
        for _ in range(periods):
            mission.period()
            measured = mission.drives.state(mission.t, float("inf"))
            if measured is None:
                continue
            state = ActuatorState(measured[0], measured[1])
            p = mission.planner
            reference = ActuatorReference(p.position, p.velocity, p.acceleration)
            for mode, law in laws.items():
                timed(times[mode], law.compute)(state, reference, mission.dt)
            stamp = conversions.stamp_from_seconds(mission.t)
            arm_position, arm_velocity = measured[0][4:], measured[1][4:]
            for name, args in (
                    ("joint_states message", (stamp, arm_position, arm_velocity, arm_velocity)),
                    ("odom message", (stamp, mission.odometry, measured[1][:3])),
                    ("reference message", (stamp, p.position, p.velocity, p.acceleration, mission.dt))):
                timed(times[name], streams[name].message)(*args)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=4000, help="control periods timed (>= 2000)")
    args = parser.parse_args(argv)
    if args.calls < 2000:
        parser.error("--calls must be >= 2000 for a p99 worth reading")
    times = measure(args.calls)
    print(f"{'us per call':22s} {'calls':>6s} {'median':>9s} {'p99':>9s} {'max':>9s}")
    for name, seconds in times.items():
        print(summary(name, seconds))
    return 0


if __name__ == "__main__":
    sys.exit(main())
