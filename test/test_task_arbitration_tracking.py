"""The planner moves its reference only while the controller tracks it (/hybrid_controller/tracking, or a
stand-in published here): otherwise the reference is the measured pose at rest, and when tracking resumes
motion restarts from there within the planner's limits. On the simulated robot: no lunge after
hybrid_controller deactivated and activated again (the TCP's true speed stays within tcp_max_speed)."""
from __future__ import annotations

import threading
import time

import numpy as np
import pinocchio as pin
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from harness import activate, deactivate
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from test_task_arbitration_harness import REFERENCE, pose_msg, running, status, value
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.nodes.sim import STACK
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.graph import RosGraph, params_from_file

pytestmark = pytest.mark.live

CONTROLLER_TOPIC = "/hybrid_controller/tracking"
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
WHEEL_ACCELERATION, JOINT_ACCELERATION, RATE = 8.0, 2.0, 100.0     # rad/s^2, Hz: given to the node
TRACKING_ALLOWANCE = 1.5
"""The true TCP's speed may exceed the planner's tcp_max_speed by this factor (the controller's ripple)."""


class TrackingStandIn:
    """Publishes ``flag()`` on a tracking topic every ``period`` s while ``running`` is set (the contract of
    hybrid_controller: latched, on every change and at >= 5 Hz)."""

    def __init__(self, g: RosGraph, topic: str, flag, period: float = 0.05) -> None:
        self.pub = g.probe.create_publisher(Bool, topic, LATCHED)
        self.flag, self.period = flag, period
        self.running = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.running.is_set():
                self.pub.publish(Bool(data=bool(self.flag())))
            time.sleep(self.period)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def held(refs: list[JointTrajectory], position: np.ndarray) -> bool:
    """Every reference is ``position`` at rest."""
    return bool(refs) and all(np.allclose(r.points[0].positions, position, atol=1e-12)
                              and not np.any(r.points[0].velocities) for r in refs)


def test_reference_held_without_tracking_and_resumed_within_the_limits(robot_config) -> None:
    """The node's default topic, /hybrid_controller/tracking, published here by the probe."""
    with running(robot_config, controller_tracking_topic=None, controller_tracking_timeout=0.5,
                 control_rate=RATE, wheel_max_acceleration=WHEEL_ACCELERATION,
                 joint_max_acceleration=JOINT_ACCELERATION) as (g, state, send):
        tracking = [False]
        stand_in = TrackingStandIn(g, CONTROLLER_TOPIC, lambda: tracking[0])
        try:
            # Nothing from a controller yet: the goal is taken, the reference stays the measurement at rest.
            send.and_wait("/whole_body/goal", pose_msg(g, [1.2, 0.3, 0.8]), key="goal")
            t0 = time.monotonic()
            time.sleep(0.6)
            assert held(g.probe.since(REFERENCE, t0), state.position)
            assert "controller not tracking" in status(g).message and value(g, "controller_tracking") == "no"
            assert status(g).level == diagnostics.WARN and value(g, "state") == "moving"
            # The controller says False: still held.
            stand_in.running.set()
            t0 = time.monotonic()
            time.sleep(0.5)
            assert held(g.probe.since(REFERENCE, t0), state.position)
            # It tracks: the reference sets off from the measured pose, from rest, within the acceleration limits.
            t_on = time.monotonic()
            tracking[0] = True
            g.wait_for(lambda: value(g, "controller_tracking") == "yes", 2.0, "tracking in the status")
            time.sleep(1.0)
            refs = g.probe.since(REFERENCE, t_on - 0.2)       # from within the held stretch
            moving = [i for i, r in enumerate(refs) if np.any(r.points[0].velocities)]
            assert moving, "the reference must move once the controller tracks"
            first = refs[moving[0] - 1] if moving[0] > 0 else None
            assert first is not None and held([first], state.position), "motion starts from the measured pose"
            # The first 0.3 s: the robot here never follows, and 0.45 s at 2 rad/s^2 would take the reference
            # beyond resync_threshold (0.2 rad) from it, which restarts it (a different matter).
            start = conversions.seconds_from_stamp(first.header.stamp)
            ramp = [r for r in refs[moving[0] - 1:] if conversions.seconds_from_stamp(r.header.stamp) < start + 0.3]
            v = np.array([r.points[0].velocities for r in ramp])
            stamps = np.array([conversions.seconds_from_stamp(r.header.stamp) for r in ramp])
            consecutive = np.diff(stamps) < 1.5 / RATE
            limits = np.concatenate([np.full(4, WHEEL_ACCELERATION), np.full(6, JOINT_ACCELERATION)]) / RATE
            assert consecutive.sum() > 15
            assert np.abs(v[-1]).max() > 0.1, "it did speed up"
            assert np.all(np.abs(np.diff(v, axis=0))[consecutive] <= limits * 1.0001 + 1e-12)
            assert "controller not tracking" not in status(g).message
            # The controller falls silent (its last word was True): after the timeout, held again.
            stand_in.running.clear()
            t_silent = time.monotonic()
            g.wait_for(lambda: held(g.probe.since(REFERENCE, time.monotonic() - 0.05), state.position), 2.0,
                       "the reference held after the tracking message timed out")
            assert time.monotonic() - t_silent >= 0.5 - 0.06, "held before controller_tracking_timeout"
            # The status says why from its next report on (it is periodic: the one before may still be newest).
            g.wait_for(lambda: f"no word on {CONTROLLER_TOPIC}" in status(g).message, 1.0, "the reason in the status")
            assert value(g, "goal") != "none", "the goal is kept while held"
        finally:
            stand_in.close()


def sim_graph(**task_arbitration) -> RosGraph:
    common, per_node = params_from_file(str(config_file("sim.yaml")))
    per_node.setdefault("task_arbitration", {}).update(task_arbitration)
    return RosGraph(list(STACK), common, per_node)


def arm_speeds(samples: list[tuple[float, np.ndarray, np.ndarray]], window: float = 0.05) -> np.ndarray:
    """The TCP's speed relative to the platform (what tcp_max_speed bounds: its world velocity less the platform's
    carriage v_base + omega x r) over ``window`` s of plant time, from (time, TCP position, platform pose)
    samples."""
    t = np.array([s[0] for s in samples])
    x = np.array([s[1] for s in samples])
    base = np.array([s[2] for s in samples])
    speeds = []
    for i in range(len(t)):
        j = int(np.searchsorted(t, t[i] - window))
        if t[i] - t[j] >= 0.5 * window:
            dt = t[i] - t[j]
            (vx, vy, omega), r = (base[i] - base[j]) / dt, x[j, :2] - base[j, :2]
            carriage = np.array([vx - omega * r[1], vy + omega * r[0], 0.0])
            speeds.append(np.linalg.norm((x[i] - x[j]) / dt - carriage))
    return np.array(speeds)


def test_no_lunge_after_deactivate_and_activate() -> None:
    """Mid-motion, deactivating the controller brakes the robot; the planner must not run on meanwhile. On
    activate the true TCP (fake_hardware's plant) speeds up from rest and stays within tcp_max_speed, and the
    goal is still reached for: the tracking flag from hybrid_controller itself, over the graph (the same
    behaviour in simulated time: test_mission_simulated)."""
    with sim_graph(controller_tracking_topic=CONTROLLER_TOPIC) as g:
        fake, controller, node = g.nodes["fake_hardware"], g.nodes["hybrid_controller"], g.nodes["task_arbitration"]
        g.probe.record("/whole_body/status", DiagnosticArray)
        g.probe.record(REFERENCE, JointTrajectory)
        g.probe.record("/wheel_states", JointState)
        g.wait_for(lambda: controller.mode == "active" and value(g, "state") == "idle"
                   and value(g, "controller_tracking") == "yes", 15.0, "the stack to come up")
        tcp0 = fake.plant.tcp_pose()
        goal = tcp0.translation + np.array([0.6, 0.3, -0.1])
        g.probe.create_publisher(PoseStamped, "/whole_body/goal", 10).publish(conversions.pose_stamped(
            "odom", g.probe.get_clock().now().to_msg(), pin.SE3(tcp0.rotation, goal)))
        time.sleep(1.5)
        assert np.linalg.norm(fake.plant.tcp_pose().translation - tcp0.translation) > 0.05, "moving"
        assert deactivate(g)
        g.wait_for(lambda: "controller not tracking" in status(g).message, 2.0, "the planner to hold")
        # Held at the measured pose for as long as the robot is stopped: each reference is where the plant's
        # arm is (ground truth) and where the wheels are measured, at rest. (Running on, the reference would
        # drift up to resync_threshold = 0.2 from it, and the controller close that gap at once on activate.)
        t_held = time.monotonic()
        time.sleep(2.0)
        for ref in g.probe.since(REFERENCE, t_held)[-50:]:
            np.testing.assert_allclose(ref.points[0].positions[4:], fake.plant.state.q, atol=0.01)
            np.testing.assert_allclose(ref.points[0].positions[:4], g.probe.latest("/wheel_states").position,
                                       atol=0.01)
            assert not np.any(ref.points[0].velocities)
        tcp_stopped = fake.plant.tcp_pose().translation.copy()
        samples: list[tuple[float, np.ndarray, np.ndarray]] = []
        done = threading.Event()

        def sample() -> None:
            while not done.is_set():
                with fake._lock:       # noqa: SLF001 - the plant between two of its steps, not mid-step
                    samples.append((fake.plant.state.time, fake.plant.tcp_pose().translation.copy(),
                                    fake.plant.state.base_pose.copy()))
                time.sleep(0.004)

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        t_enable = time.monotonic()
        assert activate(g)
        time.sleep(4.0)
        done.set()
        sampler.join()
        limit = node.params["tcp_max_speed"]
        # What the planner commands: the arm's share of the TCP velocity, J(q)'s arm columns times the arm rates
        # of each reference (Eq. 17-18; its norm does not depend on the platform's pose, the whole robot turns
        # with it). The platform's carriage is bounded by base_max_speed, not by this.
        commanded = [np.linalg.norm(node.kinematics.whole_body_jacobian(np.zeros(3), np.array(
            r.points[0].positions[4:]))[:3, 4:] @ np.array(r.points[0].velocities[4:]))
            for r in g.probe.since(REFERENCE, t_enable)]
        assert len(commanded) > 100 and max(commanded) <= 1.01 * limit, max(commanded)
        # What the TCP really does relative to the platform, over 0.1 s: a lunge is a sustained motion (the one
        # this guards against was 0.82 m/s). Measured in six runs, as world speeds before the limit bounded the
        # arm's share: 0.26-0.35 m/s over 50 ms, 0.26-0.28 over 0.2 s; before the controller compared each
        # reference at its sample's instant with the coupled inertia, the one-process sim added jerks of up to
        # 0.7 m/s over 50 ms.
        speeds = arm_speeds(samples, window=0.1)
        assert speeds.max() <= TRACKING_ALLOWANCE * limit, \
            f"lunge: {speeds.max():.3f} m/s against tcp_max_speed {limit}"
        t, base = np.array([x[0] for x in samples]), np.array([x[2][:2] for x in samples])
        k = int(np.searchsorted(t, t[0] + 0.1))
        platform = np.linalg.norm(base[k:] - base[:-k], axis=1) / (t[k:] - t[:-k])
        assert platform.max() <= TRACKING_ALLOWANCE * node.params["base_max_speed"], platform.max()
        # Motion resumes toward the goal: what was left at the stop (0.08-0.42 m, by formulation) at least halves.
        left, now = (float(np.linalg.norm(p - goal)) for p in (tcp_stopped, fake.plant.tcp_pose().translation))
        assert now < 0.5 * left, f"motion must resume toward the goal ({left:.3f} m left at the stop, {now:.3f} now)"
