"""Hostile input to the whole one-process stack: thousands of random CAN frames on both buses (junk, error and
RTR frames, implausible feedback, forged heartbeats), random goals and random references, all at once (issue 10).

What must hold throughout, judged from outside: no exception escapes a callback (every node's own counter
stays 0 and every node keeps publishing), nothing non-finite is published, every commanded torque is
within the actuators' limits, and every time the controller arms (brake -> hold or active) the first
periods command only what holding the arm still needs.
"""
from __future__ import annotations

import math
import struct
import threading
import time

import can
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from harness import activate, sim_graph
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from mobmanip_ros.core.coupled_inertia import CoupledInertia
from mobmanip_ros.hardware.protocol import AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, CanSimpleCodec, MessageId

pytestmark = pytest.mark.live

FRAMES = 4000
GOALS = 150
REFERENCES = 150
EXTREMES = [math.nan, math.inf, -math.inf, 1e308, -1.7976931348623157e308, 1e-308, -0.0, 0.0, 1e200, 3.0]
ARMING_PERIODS = 3
"""Periods after an arming judged as its transition."""
ROGUE = "rogue"
"""frame_id of the fuzz's own references, to tell them from the planner's."""
HOLD_MARGIN = np.array([15.0, 15.0, 15.0, 3.0, 3.0, 3.0])


def random_frame(rng: np.random.Generator, codec: CanSimpleCodec) -> can.Message:
    kind = rng.choice(6, p=[0.3, 0.15, 0.15, 0.2, 0.19, 0.01])     # forged heartbeats rare: each may fault
    node = int(rng.integers(0, 8))
    if kind == 0:      # anything
        return can.Message(arbitration_id=int(rng.integers(0, 0x800)), data=rng.bytes(int(rng.integers(0, 9))),
                           is_extended_id=False)
    if kind == 1:      # error frame with an error class that is also a feedback id
        return can.Message(arbitration_id=int(rng.choice([0x009, 0x001, 0x014, 0x040])), data=rng.bytes(8),
                           is_error_frame=True, is_extended_id=False)
    if kind == 2:
        return can.Message(arbitration_id=node << 5 | MessageId.GET_ENCODER_ESTIMATES, is_remote_frame=True,
                           dlc=8, is_extended_id=False)
    if kind == 3:      # implausible or extreme encoder estimates from a real node id
        value = float(rng.choice([1e6, -1e6, 1e30, 3.4e38, 12.5, 0.0]))
        return can.Message(arbitration_id=node << 5 | MessageId.GET_ENCODER_ESTIMATES,
                           data=struct.pack("<ff", value, float(rng.choice([0.0, 1e6, -5e3]))), is_extended_id=False)
    if kind == 4:      # raw float bytes: NaN and inf patterns among them
        return can.Message(arbitration_id=node << 5 | int(rng.choice([0x009, 0x014])), data=rng.bytes(8),
                           is_extended_id=False)
    can_id, data = codec.encode_heartbeat(node, axis_error=int(rng.choice([0, AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, 0x1])),
                                          axis_state=int(rng.choice([1, 8, 3])))
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False)


def random_goal(rng: np.random.Generator, probe) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id = str(rng.choice(["odom", "odom", "map", ""]))
    now = probe.get_clock().now().nanoseconds * 1e-9
    stamp = float(rng.choice([now, now + 3600.0, now - 60.0, 0.0, now]))
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int((stamp % 1) * 1e9)
    p, o = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = (float(rng.choice(EXTREMES)) if rng.random() < 0.5 else float(rng.uniform(-2, 2))
                     for _ in range(3))
    o.x, o.y, o.z, o.w = (float(rng.choice(EXTREMES)) if rng.random() < 0.3 else float(rng.uniform(-1, 1))
                          for _ in range(4))
    return msg


def random_reference(rng: np.random.Generator, names: tuple[str, ...], probe) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = probe.get_clock().now().to_msg()
    msg.header.frame_id = ROGUE
    msg.joint_names = list(names) if rng.random() < 0.8 else list(rng.permutation(names))[:int(rng.integers(0, 11))]
    for _ in range(int(rng.choice([1, 1, 1, 0, 2]))):
        point = JointTrajectoryPoint()
        n = len(msg.joint_names) if rng.random() < 0.9 else int(rng.integers(0, 12))
        point.positions = [float(rng.choice(EXTREMES)) if rng.random() < 0.1 else float(rng.uniform(-3, 3))
                           for _ in range(n)]
        point.velocities = [float(rng.choice(EXTREMES)) if rng.random() < 0.1 else 0.0 for _ in range(n)]
        point.accelerations = [0.0] * n
        msg.points.append(point)
    return msg


def test_random_frames_goals_and_references_cannot_hurt(arm_dynamics, robot_config) -> None:
    rng = np.random.default_rng(20261213)
    codec = CanSimpleCodec()
    with sim_graph() as g:
        for topic, kind in (("/effort_command", JointState), ("/whole_body/reference", JointTrajectory),
                            ("/odom", Odometry), ("/joint_states", JointState), ("/wheel_states", JointState),
                            ("/whole_body/status", DiagnosticArray)):
            g.probe.record(topic, kind)
        controller, fake = g.nodes["hybrid_controller"], g.nodes["fake_hardware"]
        g.wait_for(lambda: controller.mode == "active", 10.0, "the stack to come up")
        cycles: list[tuple[str, str, np.ndarray, np.ndarray]] = []  # (mode before, after, torque, true posture)
        supervisor = controller.loop.supervisor
        cycle = supervisor.cycle

        def observed_cycle(now: float) -> np.ndarray:   # observation only, lossless (the probe drops under load)
            before = supervisor.mode
            torque = cycle(now)
            cycles.append((before, supervisor.mode, torque.copy(), fake.plant.state.q.copy()))
            return torque
        supervisor.cycle = observed_cycle
        goals = g.probe.create_publisher(PoseStamped, "/whole_body/goal", 10)
        base_goals = g.probe.create_publisher(PoseStamped, "/whole_body/base_goal", 10)
        references = g.probe.create_publisher(JointTrajectory, "/whole_body/reference", 10)
        buses = [can.Bus(interface="virtual", channel=g.channels[c]) for c in ("wheel_bus_channel", "arm_bus_channel")]
        stop = threading.Event()

        def inject_frames() -> None:
            for i in range(FRAMES):
                if stop.is_set():
                    return
                buses[i % 2].send(random_frame(rng, codec))
                time.sleep(0.0015)
        injector = threading.Thread(target=inject_frames, daemon=True)
        t0 = time.monotonic()
        try:
            injector.start()
            for i in range(max(GOALS, REFERENCES)):
                if i < GOALS:
                    (goals if i % 3 else base_goals).publish(random_goal(rng, g.probe))
                if i < REFERENCES:
                    references.publish(random_reference(rng, controller.names, g.probe))
                if i % 15 == 0:          # recover what a forged heartbeat faulted, so arming is exercised too
                    activate(g)      # refused (False) unless a fault deactivated the controller
                time.sleep(0.03)
            injector.join(timeout=30.0)
        finally:
            stop.set()
            for bus in buses:
                bus.shutdown()
        time.sleep(1.0)
        t1 = time.monotonic()
        # Every node is alive and none caught an exception.
        for topic in ("/effort_command", "/whole_body/reference", "/joint_states", "/wheel_states",
                      "/whole_body/status"):
            assert g.probe.since(topic, t1 - 0.5), f"{topic} stopped"
        assert controller.loop.callback_errors == 0
        assert g.nodes["wheel_odometry"]._callback_errors == 0 and g.nodes["arm_joint_state"]._callback_errors == 0
        assert g.nodes["task_arbitration"]._callback_errors == 0
        # Nothing non-finite went out; every torque within the limits.
        cycles = list(cycles)                                 # the loop still runs
        efforts = np.array([torque for _, _, torque, _ in cycles])
        assert np.isfinite(efforts).all() and np.all(np.abs(efforts) <= controller.loop.stack.effort_limits + 1e-9)
        for m in g.probe.since("/whole_body/reference", t0):
            if m.header.frame_id == ROGUE:
                continue                                  # the fuzz's own
            p = m.points[0]
            assert np.isfinite(p.positions).all() and np.isfinite(p.velocities).all()
        for m in g.probe.since("/odom", t0):
            pose = [m.pose.pose.position.x, m.pose.pose.position.y, m.twist.twist.linear.x, m.twist.twist.angular.z]
            assert np.isfinite(pose).all() and abs(pose[2]) < 5.0, f"/odom {pose}"
        # Every arming starts from the measured state: its first periods command what holding the arm needs, plus
        # at most the inertia times the reference limiter's acceleration bounds (a rogue reference may pull; after
        # that the law tracks it, within the limiter's bounds, which is motion, not a transition's kick). The
        # inertia is the whole body's in actuator space (core/coupled_inertia.py), as the law's feedback scales by
        # it (feedback_inertia: coupled): an arm row also answers the wheels' accelerations, through the arm's
        # reaction on the platform. (With the arm's own H(q) alone the bound missed that term, and a shoulder_lift
        # arming once came to 36.1 N m against 34.7.)
        params = controller.params
        assert params["feedback_inertia"] == "coupled", "the bound below is the coupled law's"
        a_limits = 1.25 * np.array([params["reference_wheel_acceleration_limit"]] * 4   # the limiter's jitter margin
                                   + [params["reference_joint_acceleration_limit"]] * 6)
        coupled = CoupledInertia(robot_config)
        armings = [i for i, (before, after, _, _) in enumerate(cycles)
                   if before in ("brake", "fault") and after in ("hold", "active")]
        for i in armings:
            for _, _, torque, q in cycles[i:i + ARMING_PERIODS]:
                if np.any(torque[4:] != 0.0):                 # armed (a refused input sends the brake's zeros)
                    excess = np.abs(torque[4:] - arm_dynamics.gravity(q))
                    bound = HOLD_MARGIN + np.abs(coupled.matrix_unchecked(np.asarray(q, float))[4:]) @ a_limits
                    assert np.all(excess <= bound), f"arming kick {np.round(excess, 1)} N m over {np.round(bound, 1)}"
        print(f"fuzz: {FRAMES} frames, {GOALS} goals, {REFERENCES} references; {len(cycles)} cycles, "
              f"{len(armings)} armings; modes seen {sorted({after for _, after, _, _ in cycles})}")
