"""task_arbitration with an external localisation: it plans on that pose and estimates the wheels' traction."""
from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from harness import HOME
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from mobmanip_ros.nodes.task_arbitration import TaskArbitration
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.graph import RosGraph

pytestmark = pytest.mark.live

SPEED, TRACTION = 0.2, 0.2     # m/s the wheels claim; fraction the platform really makes (slip 0.8)


def drive(g: RosGraph, robot_config, seconds: float, with_localization: bool) -> None:
    """Publish a platform whose wheels turn for SPEED while it moves at TRACTION * SPEED."""
    p = g.probe
    pubs = {t: p.create_publisher(m, t, 10) for t, m in (("/joint_states", JointState), ("/wheel_states", JointState),
                                                          ("/odom", Odometry), ("/localization", Odometry))}
    wheels = robot_config.platform.wheel_names
    rate = SPEED / robot_config.platform.wheel_radius
    start = time.monotonic()
    while (t := time.monotonic() - start) < seconds:
        stamp = p.get_clock().now().to_msg()
        pubs["/joint_states"].publish(conversions.joint_state(stamp, robot_config.arm.joint_names, HOME, np.zeros(6)))
        pubs["/wheel_states"].publish(conversions.joint_state(stamp, wheels, np.full(4, rate * t), np.full(4, rate)))
        pubs["/odom"].publish(conversions.odometry("odom", "base_link", stamp, np.array([SPEED * t, 0.0, 0.0]),
                                                   np.array([SPEED, 0.0, 0.0])))
        if with_localization:
            pubs["/localization"].publish(conversions.odometry(
                "odom", "base_link", stamp, np.array([TRACTION * SPEED * t, 0.0, 0.0]),
                np.array([TRACTION * SPEED, 0.0, 0.0])))
        time.sleep(0.01)


def traction_reported(g: RosGraph) -> float:
    msg = g.probe.latest("/whole_body/status")
    return float(diagnostics.value(msg.status[0], "traction"))


@pytest.mark.parametrize("localized", [True, False])
def test_traction_estimated_only_from_an_external_localisation(robot_config, localized) -> None:
    params = {"control_rate": 100.0, "localization_topic": "/localization" if localized else "",
              "controller_tracking_topic": ""}      # no controller here: plan without waiting for one
    with RosGraph([TaskArbitration], params) as g:
        g.probe.record("/whole_body/status", DiagnosticArray)
        g.probe.record("/tcp_pose", PoseStamped)
        drive(g, robot_config, 3.0, with_localization=True)
        node = g.nodes["task_arbitration"]
        # /tcp_pose is the TCP at the pose the planner uses: the localised one, or the wheel odometry's.
        tcp_x = g.probe.latest("/tcp_pose").pose.position.x
        offset = node.kinematics.tcp_pose(np.zeros(3), HOME).translation[0]
        speed = TRACTION * SPEED if localized else SPEED
        assert tcp_x - offset == pytest.approx(speed * 3.0, abs=0.03)
        assert traction_reported(g) == (pytest.approx(TRACTION, abs=0.02) if localized else 1.0)
