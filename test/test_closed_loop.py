"""Closed loop on the fake hardware: goals to motion through every node, safety, slip (issue 4)."""
from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from harness import activate, deactivate, sim_graph
from std_srvs.srv import SetBool
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.hardware.protocol import AxisState
from mobmanip_ros.nodes.fake_hardware import FakeHardware
from mobmanip_ros.nodes.hybrid_controller import HybridControllerNode
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.graph import RosGraph

pytestmark = pytest.mark.live

STATUS = "/whole_body/status"


def status_value(g: RosGraph, key: str) -> str | None:
    arr = g.probe.latest(STATUS)
    return None if arr is None else diagnostics.value(arr.status[0], key)


def start(g: RosGraph):
    g.probe.record(STATUS, DiagnosticArray)
    g.probe.record("/whole_body/reference", JointTrajectory)
    g.wait_for(lambda: g.nodes["hybrid_controller"].mode == "active" and status_value(g, "state") == "idle", 10.0,
               "the stack to come up")
    return g.probe.create_publisher(PoseStamped, "/whole_body/goal", 10)


def send_goal(g: RosGraph, publisher, position, frame: str = "odom", stamp=None) -> None:
    rotation = g.nodes["fake_hardware"].plant.tcp_pose().rotation
    msg = conversions.pose_stamped(frame, stamp or g.probe.get_clock().now().to_msg(),
                                   pin.SE3(rotation, np.asarray(position, float)))
    publisher.publish(msg)


def true_tcp(g: RosGraph) -> np.ndarray:
    return g.nodes["fake_hardware"].plant.tcp_pose().translation


def settled_tcp(g: RosGraph, seconds: float = 0.5) -> np.ndarray:
    """The true TCP's median position over ``seconds`` (what "settled" means, ripple aside)."""
    samples = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        samples.append(true_tcp(g))
        time.sleep(0.02)
    return np.median(samples, axis=0)


def wait_reached(g: RosGraph, timeout: float, hold: float = 1.0) -> None:
    """Until the status has said "reached" for ``hold`` s without a break."""
    time.sleep(0.5)
    deadline, since = time.monotonic() + timeout, None
    while True:
        reached = status_value(g, "state") == "reached"
        since = (since or time.monotonic()) if reached else None
        if since is not None and time.monotonic() - since >= hold:
            return
        assert time.monotonic() < deadline, f"the goal was not reached and held within {timeout} s"
        time.sleep(0.05)


def test_far_goal_is_reached_by_platform_and_arm() -> None:
    with sim_graph() as g:
        publisher = start(g)
        start_tcp, base0 = true_tcp(g), g.nodes["fake_hardware"].plant.state.base_pose.copy()
        goal = start_tcp + np.array([1.5, 0.0, -0.1])
        send_goal(g, publisher, goal)
        wait_reached(g, 45.0)
        assert np.linalg.norm(settled_tcp(g) - goal) < 0.005, "TCP must settle within 5 mm (ground truth)"
        travel = np.linalg.norm(g.nodes["fake_hardware"].plant.state.base_pose[:2] - base0[:2])
        assert travel > 1.0, f"the platform must carry the arm (moved {travel:.2f} m)"
        # Null-space identities on the live run: each priority order kept its primary task exact.
        residuals = [float(diagnostics.value(a.status[0], k)) for _, a in g.probe.messages[STATUS]
                     for k in ("primary_residual_1", "primary_residual_2")]
        assert max(residuals) < 1e-6
        # The reference never jumped: velocity steps within the acceleration limits.
        # (consecutive messages only: under load the probe may drop some)
        refs = [m for _, m in g.probe.messages["/whole_body/reference"]]
        stamps = np.array([conversions.seconds_from_stamp(r.header.stamp) for r in refs])
        v = np.array([r.points[0].velocities for r in refs])
        limits = g.nodes["task_arbitration"].planner.acceleration_limits
        dt = 1.0 / g.nodes["task_arbitration"].params["control_rate"]
        # Not into a held reference: while the controller does not track (a brake under load), the planner holds
        # its reference at the measured pose, at rest, and the motion restarts from there.
        held = np.all(v[1:] == 0.0, axis=1)
        consecutive = (np.diff(stamps) < 1.5 * dt) & ~held
        assert consecutive.sum() > 100
        assert np.all(np.abs(np.diff(v, axis=0))[consecutive] <= limits * dt * 1.001 + 1e-9)


def test_goal_within_reach_is_reached_mostly_by_the_arm() -> None:
    with sim_graph() as g:
        publisher = start(g)
        base0 = g.nodes["fake_hardware"].plant.state.base_pose.copy()
        goal = true_tcp(g) + np.array([-0.1, -0.15, -0.1])
        send_goal(g, publisher, goal)
        wait_reached(g, 20.0)
        assert np.linalg.norm(settled_tcp(g) - goal) < 0.005
        assert np.linalg.norm(g.nodes["fake_hardware"].plant.state.base_pose[:2] - base0[:2]) < 0.03


BAD_GOALS = (
    (lambda g, tcp: dict(position=[np.nan, 0.0, 0.8]), "NaN"),
    (lambda g, tcp: dict(position=tcp, frame="map"), "frame 'map'"),
    (lambda g, tcp: dict(position=tcp + [0.1, 0, 0], stamp=conversions.stamp_from_seconds(
        g.probe.get_clock().now().nanoseconds * 1e-9 - 60.0)), "stamped"),
    (lambda g, tcp: dict(position=[1.0, 0.0, 2.5]), "outside what the arm reaches"),
)
"""A NaN, an unknown frame, a goal stamped a minute ago, an unreachable height: each with its reason."""


def test_bad_goals_are_rejected_and_the_robot_holds() -> None:
    """One graph, the bad goals one after another: each is counted and named in the status, the robot stays."""
    with sim_graph() as g:
        publisher = start(g)
        time.sleep(2.0)                      # the arm settles under the payload the model lacks
        tcp = true_tcp(g)
        for count, (make_goal, reason) in enumerate(BAD_GOALS, start=1):
            send_goal(g, publisher, **make_goal(g, tcp))
            g.wait_for(lambda count=count: status_value(g, "rejected_goals") == str(count), 3.0,
                       f"rejection {count} in the status")
            assert reason in g.probe.latest(STATUS).status[0].message
        time.sleep(1.0)
        assert status_value(g, "state") == "idle"
        assert np.linalg.norm(true_tcp(g) - tcp) < 0.003


def test_deactivate_brakes_at_once_and_activate_resumes() -> None:
    with sim_graph() as g:
        start(g)
        fake = g.nodes["fake_hardware"]
        assert deactivate(g)
        assert g.nodes["hybrid_controller"].mode == "brake"       # the safe command went out with the reply
        # Deactivate is a controlled stop: an arm still settling is stopped under torque, then put on its brakes.
        g.wait_for(lambda: all(a.state == AxisState.IDLE for a in fake._axes[4:]), 1.0, "every arm drive idle")
        # The wheels, at rest here, are held at zero speed for the stop's settling time, then idle too.
        g.wait_for(lambda: all(a.state == AxisState.IDLE for a in fake._axes[:4]), 1.0, "every wheel drive idle")
        held = fake.plant.state.q.copy()
        time.sleep(0.5)
        np.testing.assert_allclose(fake.plant.state.q, held, atol=2e-3)
        assert g.nodes["hybrid_controller"].mode == "brake"       # latched: fresh data alone does not resume
        assert activate(g)
        g.wait_for(lambda: g.nodes["hybrid_controller"].mode == "active", 1.0, "active again after activate")


def test_stale_feedback_brakes_and_fresh_feedback_resumes() -> None:
    with sim_graph() as g:
        start(g)
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        g.probe.call(SetBool, "/fake_hardware/set_feedback_enabled", SetBool.Request(data=False))
        t_cut = time.monotonic()
        g.wait_for(lambda: controller.mode == "brake", 0.5, "brake on stale state")
        assert time.monotonic() - t_cut < controller.params["max_state_age"] + 0.1
        g.wait_for(lambda: all(not a.powered for a in fake._axes), 1.0, "drives idle")
        g.probe.call(SetBool, "/fake_hardware/set_feedback_enabled", SetBool.Request(data=True))
        g.wait_for(lambda: controller.mode == "active", 2.0, "active on fresh state")


def test_no_reference_holds_the_arm_where_it_is() -> None:
    with sim_graph(stack=(FakeHardware, HybridControllerNode)) as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        g.wait_for(lambda: controller.mode == "hold", 5.0, "hold without a reference")
        q0 = fake.plant.state.q.copy()
        time.sleep(2.0)
        assert controller.mode == "hold" and all(a.powered for a in fake._axes[4:])
        assert np.abs(fake.plant.state.q - q0).max() < 0.02, "gravity + PD hold keeps the arm in place"


def test_slip_windows_keep_the_error_bounded_and_it_recovers() -> None:
    with sim_graph(slip_windows=[2.0, 4.0], slip_ratio=[0.8] * 4) as g:
        publisher = start(g)
        goal = true_tcp(g) + np.array([1.5, 0.0, -0.1])
        send_goal(g, publisher, goal)
        wait_reached(g, 40.0)
        fake = g.nodes["fake_hardware"]
        assert fake.plant.state.time > 4.0
        # Against odometry the goal is met; the slip's drift is invisible to the encoders and stays as the
        # offset of the true TCP from where odometry puts it (what an external localisation would correct).
        odom = g.nodes["wheel_odometry"].pose
        kinematics = g.nodes["task_arbitration"].kinematics
        tcp_by_odometry = kinematics.tcp_pose(odom, fake.plant.state.q).translation
        drift = float(np.linalg.norm(odom[:2] - fake.plant.state.base_pose[:2]))
        assert drift > 0.01, "the slip window must have cost the odometry something"
        assert np.linalg.norm(tcp_by_odometry - goal) < 0.005
        offset = np.linalg.norm(true_tcp(g) - tcp_by_odometry)
        assert abs(np.linalg.norm(true_tcp(g) - goal) - offset) < 0.005
