"""The closed loop on the fake hardware through a live graph: what needs the nodes' ROS surface (goal rejection
in the status, lifecycle, the fake's feedback service). Goals to motion, and slip, run in simulated time
(test_mission_simulated.py)."""
from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from harness import activate, deactivate, sim_graph
from std_srvs.srv import SetBool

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
