"""The planner steps on arm samples, but its time follows the clock: /joint_states that come faster than
control_rate (a second publisher, a burst after a stall) must not make the reference accelerate faster than its
limits allow in real time (found by a hostile review: before, each sample advanced one nominal period)."""
from __future__ import annotations

import time

import numpy as np
import pytest
from test_task_arbitration_harness import planar_point, pose_msg, references_since, running

from mobmanip_ros.core.arbitration import PlannerParameters

pytestmark = pytest.mark.live

CONTROL_RATE = 100.0     # the harness's


def test_samples_four_times_faster_than_the_rate_do_not_speed_the_planner_up(robot_config) -> None:
    limit = PlannerParameters().wheel_max_acceleration
    window = 0.6     # s accelerating, before the reference strays from the resting feeder by the resync gap
    with running(robot_config, feeder={"period": 0.25 / CONTROL_RATE}) as (g, _, send):
        t0 = time.monotonic()
        send.publish("/whole_body/goal", pose_msg(g, planar_point((0.0, 0.0, 0.0), 2.0, 0.0, 0.6)))
        time.sleep(window)
        refs = references_since(g, t0)
        elapsed = time.monotonic() - t0
    speed = max(float(np.abs(r.points[0].velocities[:4]).max()) for r in refs)
    assert speed > 0, "the platform's reference did not start"
    assert len(refs) <= 1.05 * CONTROL_RATE * elapsed + 2, f"{len(refs)} steps in {elapsed:.2f} s at {CONTROL_RATE} Hz"
    # From rest, the planner's time at most half a period ahead of the clock: the speed it can have reached.
    assert speed <= limit * (elapsed + 1.5 / CONTROL_RATE)
