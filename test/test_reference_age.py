"""The controller ages its reference by the header stamp, keeps only the newest, and refuses one it cannot
age (issue 12, item 6): a reference that arrives late, or one from a clock that is behind, is stale."""
from __future__ import annotations

import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from harness import ReferenceFeed
from test_faults import controller_graph, start_position, still
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.ros import conversions

pytestmark = pytest.mark.live


@pytest.mark.parametrize("offset, expected", [(0.0, "active"), (-0.5, "hold")])
def test_a_reference_stamped_too_long_ago_is_stale_however_freshly_it_arrives(offset, expected) -> None:
    with controller_graph() as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        feed = ReferenceFeed(g, controller.names, still(start_position(fake)))
        feed.stamp_offset = offset
        try:
            feed.play()
            g.wait_for(lambda: controller.mode != "brake", 5.0, "the drives armed")
            time.sleep(1.0)
            assert controller.mode == expected, controller.reason
            if expected == "hold":
                assert "reference" in controller.reason
        finally:
            feed.close()


def test_a_reference_from_the_future_is_refused() -> None:
    with controller_graph() as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        feed = ReferenceFeed(g, controller.names, still(start_position(fake)))
        feed.stamp_offset = 5.0
        try:
            feed.play()
            time.sleep(1.5)
            assert controller.loop.supervisor._reference is None      # noqa: SLF001 - nothing was taken
            assert controller.mode in ("brake", "hold")
        finally:
            feed.close()


def test_a_reference_without_a_stamp_is_refused() -> None:
    with controller_graph() as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        publisher = g.probe.create_publisher(JointTrajectory, "/whole_body/reference", 1)
        time.sleep(0.5)
        for _ in range(20):
            msg = conversions.trajectory_point_reference(Time(), controller.names, start_position(fake),
                                                         np.zeros(10), np.zeros(10))
            publisher.publish(msg)
            time.sleep(0.02)
        time.sleep(0.3)
        assert controller.loop.supervisor._reference is None          # noqa: SLF001


@pytest.mark.parametrize("lead", [0.004, -0.0123, -1.5, 0.0])
def test_the_instant_a_reference_is_for_round_trips_through_time_from_start(lead) -> None:
    """builtin_interfaces/Duration: a negative time is a negative ``sec`` plus a positive ``nanosec``."""
    msg = conversions.trajectory_point_reference(Time(sec=100), ("a",), [0.0], [0.0], [0.0], time_from_start=lead)
    duration = msg.points[0].time_from_start
    assert 0 <= duration.nanosec < 1_000_000_000
    assert conversions.seconds_from_duration(duration) == pytest.approx(lead, abs=1e-9)


def moveit_like(stamp: Time, names: tuple[str, ...], start: np.ndarray, points: int = 50) -> JointTrajectory:
    """A planner's whole plan in one message: the shoulder 0.5 rad in 5 s on a smooth (cosine) profile."""
    msg = JointTrajectory()
    msg.header.stamp, msg.joint_names = stamp, list(names)
    for k in range(points):
        t = 5.0 * k / (points - 1)
        point = conversions.trajectory_point_reference(stamp, names, start, np.zeros(10), np.zeros(10),
                                                       time_from_start=t).points[0]
        positions, velocities = list(point.positions), [0.0] * len(names)
        positions[5] += 0.25 * (1.0 - np.cos(np.pi * t / 5.0))
        velocities[5] = 0.25 * np.pi / 5.0 * np.sin(np.pi * t / 5.0)
        point.positions, point.velocities = positions, velocities
        msg.points.append(point)
    return msg


def test_a_moveit_like_trajectory_is_refused_with_the_interface_to_use_and_the_arm_holds() -> None:
    with controller_graph() as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        start = start_position(fake)
        plan = moveit_like(g.probe.get_clock().now().to_msg(), controller.names, start)
        with pytest.raises(ValueError, match="50 points: .*send a motion as goals to task_arbitration"):
            conversions.checked_reference(plan, controller.names, conversions.seconds_from_stamp(plan.header.stamp),
                                          controller.params["max_reference_age"])
        publisher = g.probe.create_publisher(JointTrajectory, "/whole_body/reference", 1)
        time.sleep(1.0)                            # the hold settled (the payload the model lacks: ~10 mrad)
        before = fake.plant.state.q.copy()
        for _ in range(10):
            plan.header.stamp = g.probe.get_clock().now().to_msg()
            publisher.publish(plan)
            time.sleep(0.1)
        assert controller.loop.supervisor._reference is None          # noqa: SLF001 - nothing was taken
        assert controller.mode in ("brake", "hold")
        # Followed, the plan would have lifted the shoulder 48 mrad by now.
        np.testing.assert_allclose(fake.plant.state.q, before, atol=2e-3)
