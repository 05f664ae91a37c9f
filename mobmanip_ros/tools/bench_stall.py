"""``bench_stall``: the process stack's answer to a stalled or killed controller, measured from outside.

The stack runs as ``sim`` runs it (every node its own process at 250 Hz); a 1.5 m goal sets the platform
moving, and once it drives at ``--trigger-speed`` the controller is stopped (SIGSTOP for each of ``--stalls``
ms, then SIGCONT) or killed (``--kill``): with ``--target loop`` (the default) its control process, the one
that runs the loop (control/isolated.py), with ``--target node`` the ROS node's process. Per case it prints:

* the kick: per arm joint, the largest change of the commanded torque (/effort_command) over the first 10
  periods after the stall against the last command before it, N m;
* the coast: how far the platform travels (ground truth) from the signal until it rests, m;
* the controller's mode afterwards.

``--startups N`` instead starts the stack N times with no goal and prints, per start, how far the arm sits
from its initial posture (robot.yaml's home) 2 s after the controller first tracks, in mrad: the largest
joint's median over 0.5 s (the hold's offset) and the largest single sample (with the loop's ripple).

One stack at a time: it runs under SCHED_FIFO and starves everything else on the machine.
"""
from __future__ import annotations

import argparse
import os
import signal
import time
from contextlib import ExitStack

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.launcher import child_pids
from mobmanip_ros.tools.bench_realtime import START_TIMEOUT, TRUTH_TCP, Extras, start

TRUTH_ODOM = "/fake_hardware/ground_truth/odom"
GOAL_OFFSET = np.array([1.5, 0.0, 0.0])
"""m: the mission's first goal, ahead of the TCP."""
AFTER_PERIODS = 10


def controller_mode(g) -> str:
    status = next((s for _, arr in reversed(g.probe.messages["/diagnostics"][-30:]) for s in arr.status
                   if s.name == "hybrid_controller: control loop"), None)
    return "none" if status is None else f"{diagnostics.value(status, 'mode')}: {status.message[:90]}"


def latest_wall(g, topic: str):
    messages = g.probe.messages_wall[topic]
    return messages[-1][1] if messages else None


def platform_speed(msg: Odometry) -> float:
    return float(np.hypot(msg.twist.twist.linear.x, msg.twist.twist.linear.y))


def target_pid(node: int, target: str) -> int:
    """The node's pid, or its control process's (its only child)."""
    if target == "node":
        return node
    [child] = child_pids(node)
    return child


def run_case(stall: float | None, trigger_speed: float, target: str) -> dict:
    """One stack: drive, then stop ``target`` for ``stall`` s (None: kill it); the figures."""
    with ExitStack() as stack:
        g, pids, _ = start(stack, "processes", 250.0, Extras())
        for topic, kind in (("/diagnostics", DiagnosticArray), (TRUTH_TCP, PoseStamped)):
            g.probe.record(topic, kind)
        for topic, kind in ((TRUTH_ODOM, Odometry), ("/effort_command", JointState)):
            g.probe.record_wall(topic, kind)
        g.wait_for(lambda: controller_mode(g).startswith("active") and g.probe.latest(TRUTH_TCP) is not None,
                   START_TIMEOUT, "the controller tracking (it says: " + controller_mode(g) + ")")
        time.sleep(1.0)
        tcp = conversions.se3_from_pose(g.probe.latest(TRUTH_TCP).pose)
        publisher = g.probe.create_publisher(PoseStamped, topics.resolved(topics.GOAL), 10)
        g.wait_for(lambda: publisher.get_subscription_count() > 0, 5.0, "the planner subscribed to the goal")
        time.sleep(0.3)
        publisher.publish(conversions.pose_stamped("odom", g.probe.get_clock().now().to_msg(),
                                                   pin.SE3(tcp.rotation, tcp.translation + GOAL_OFFSET)))
        g.wait_for(lambda: (m := latest_wall(g, TRUTH_ODOM)) is not None and platform_speed(m) >= trigger_speed,
                   20.0, f"the platform at {trigger_speed} m/s (controller {controller_mode(g)})")
        pid = target_pid(pids["hybrid_controller"], target)
        signalled = time.time()
        at = latest_wall(g, TRUTH_ODOM)
        if stall is None:
            os.kill(pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGSTOP)
            time.sleep(stall)
            os.kill(pid, signal.SIGCONT)
        resumed = time.time()
        time.sleep(3.0)
        odom = [(t, m) for t, m in g.probe.messages_wall[TRUTH_ODOM] if t >= signalled]
        rest = next((m for t, m in odom if t > resumed and platform_speed(m) < 0.01), odom[-1][1])
        start_xy = np.array([at.pose.pose.position.x, at.pose.pose.position.y])
        rest_xy = np.array([rest.pose.pose.position.x, rest.pose.pose.position.y])
        # By each command's own stamp (its cycle's instant): the node passes them on in batches, so the time
        # one arrives says little about when it was sent.
        efforts = sorted(((conversions.seconds_from_stamp(m.header.stamp), np.array(m.effort))
                          for _, m in g.probe.messages_wall["/effort_command"]), key=lambda row: row[0])
        before = [effort for stamp, effort in efforts if stamp < signalled]
        after = [effort for stamp, effort in efforts if stamp > resumed][:AFTER_PERIODS]
        kick = (np.abs(np.array(after) - before[-1]).max(axis=0)[4:] if after and before else np.full(6, np.nan))
        return {"speed": platform_speed(at), "coast_m": float(np.linalg.norm(rest_xy - start_xy)),
                "kick": kick, "mode": controller_mode(g) if stall is not None else "killed"}


def _arm_offsets(samples: list[tuple[list[str], list[float]]], names: tuple[str, ...], home: np.ndarray
                 ) -> np.ndarray:
    """rad: per sample (joint names, positions), the arm joints' offsets from ``home``."""
    return np.array([[dict(zip(joints, positions, strict=True))[n] for n in names] - home
                     for joints, positions in samples])


def startup_offset(settle: float = 2.0, window: float = 0.5) -> dict:
    """The arm's joint offsets from robot.yaml's home posture ``settle`` s after the controller first tracks,
    with no goal sent, over the last ``window`` s: mrad, the largest joint's median (``median``), that joint
    (``joint``), the largest single sample (``largest``), and the planner's reference's median offset on that
    joint (``reference``: what the law was asked to hold); or NaNs and why (``joint``) when it never tracked."""
    with ExitStack() as stack:
        g, _, _ = start(stack, "processes", 250.0, Extras())
        g.probe.record("/diagnostics", DiagnosticArray)
        g.probe.record("/joint_states", JointState)
        g.probe.record(topics.resolved(topics.REFERENCE), JointTrajectory)
        try:
            g.wait_for(lambda: controller_mode(g).startswith("active"), START_TIMEOUT, "the controller tracking")
        except AssertionError:
            return {"median": np.nan, "largest": np.nan, "reference": np.nan,
                    "joint": f"never tracked: {controller_mode(g)}"}
        since = time.monotonic() + settle - window
        time.sleep(settle)
        robot = load_robot_config(config_file("robot.yaml"))
        names, home = robot.arm.joint_names, np.asarray(robot.arm.home_posture)
        measured = _arm_offsets([(m.name, m.position) for m in g.probe.since("/joint_states", since)], names, home)
        asked = _arm_offsets([(m.joint_names, m.points[0].positions)
                              for m in g.probe.since(topics.resolved(topics.REFERENCE), since)], names, home)
        median = np.abs(np.median(measured, axis=0))
        worst = int(np.argmax(median))
        return {"median": 1e3 * median[worst], "largest": 1e3 * np.abs(measured).max(), "joint": names[worst],
                "reference": 1e3 * abs(float(np.median(asked[:, worst])))}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--stalls", type=float, nargs="*", default=[30.0, 40.0], help="SIGSTOP durations, ms")
    parser.add_argument("--kill", action="store_true", help="also a case that SIGKILLs the target")
    parser.add_argument("--target", choices=("loop", "node"), default="loop",
                        help="the controller's control process (loop) or its ROS node's process (node)")
    parser.add_argument("--trigger-speed", type=float, default=0.3, help="platform speed (m/s) at the signal")
    parser.add_argument("--startups", type=int, default=0, help="instead: N start-ups, the arm's offset after 2 s")
    args = parser.parse_args(argv)
    if args.startups:
        print("start-up: the arm's offset from home 2 s after tracking began (mrad; the largest joint's median "
              "over 0.5 s, the reference's on that joint, the largest sample)", flush=True)
        for i in range(args.startups):
            r = startup_offset()
            print(f"  start {i + 1:2d}: {r['median']:.2f} ({r['joint']}), reference {r['reference']:.2f}, "
                  f"largest {r['largest']:.2f}", flush=True)
        return
    cases = [(f"SIGSTOP {ms:.0f} ms", ms / 1e3) for ms in args.stalls] + ([("SIGKILL", None)] if args.kill else [])
    print(f"target: the controller's {'control process' if args.target == 'loop' else 'node process'}")
    print(f"{'case':16s} {'speed m/s':>9s} {'coast m':>8s}  kick per arm joint over {AFTER_PERIODS} periods (N m)")
    for name, stall in cases:
        try:
            r = run_case(stall, args.trigger_speed, args.target)
        except AssertionError as exc:       # the stack faulted before the signal (a start-up stall): say so, go on
            print(f"{name:16s} not measured: {exc}", flush=True)
            continue
        print(f"{name:16s} {r['speed']:9.3f} {r['coast_m']:8.3f}  {np.array2string(r['kick'], precision=1)}  "
              f"{r['mode']}", flush=True)


if __name__ == "__main__":
    main()
