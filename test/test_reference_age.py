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
