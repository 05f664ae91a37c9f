"""Extreme floats through every subscription of task_arbitration: it keeps publishing finite references, no
callback fails, and it still takes a good goal afterwards. And an exception it did not foresee is caught,
counted and survived, with the reference held where the robot is."""
from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterator

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Quaternion
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from test_task_arbitration_harness import (
    LOCALIZATION,
    REFERENCE,
    all_finite,
    pose_msg,
    running,
    status,
    value,
)

from mobmanip_ros.ros import conversions, diagnostics

pytestmark = pytest.mark.live

MAX = 1.7976931348623157e308
EXTREMES = [math.nan, math.inf, -math.inf, 1e308, -1e308, MAX, -MAX, 1e-308, 5e-324, -0.0, 1e200, -1e200, 1e8]
QUATERNIONS = [(0.0, 0.0, 0.0, 0.0), (MAX, MAX, MAX, MAX), (0.0, 0.0, 0.0, 2.0), (1e-308, 0.0, 0.0, 1e-308),
               (math.nan, 0.0, 0.0, 1.0), (0.5, 0.5, 0.5, -0.5), (0.0, 0.0, 1e154, 1e154)]
STAMPS = [Time(sec=2**31 - 1, nanosec=2**32 - 1), Time(sec=-(2**31), nanosec=0), Time(sec=0, nanosec=2**32 - 1)]


def pose_messages(g) -> Iterator[PoseStamped]:
    """Every extreme in every float field of a PoseStamped, odd quaternions, odd stamps."""
    for field in ("x", "y", "z"):
        for v in EXTREMES:
            msg = pose_msg(g, [1.0, 0.0, 0.8])
            setattr(msg.pose.position, field, v)
            yield msg
    for v in EXTREMES:
        for field in ("x", "y", "z", "w"):
            msg = pose_msg(g, [1.0, 0.0, 0.8])
            setattr(msg.pose.orientation, field, v)
            yield msg
    for q in QUATERNIONS:
        yield pose_msg(g, [1.0, 0.0, 0.8], Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))
    for stamp in STAMPS:
        yield pose_msg(g, [1.0, 0.0, 0.8], stamp=stamp)


def joint_state_messages(g, names: tuple[str, ...]) -> Iterator[JointState]:
    """Each extreme as every position, as one velocity; then wrong sizes and names."""
    stamp = g.probe.get_clock().now().to_msg()
    n = len(names)
    for v in EXTREMES:
        yield conversions.joint_state(stamp, names, np.full(n, v), np.zeros(n))
        yield conversions.joint_state(stamp, names, np.zeros(n), np.concatenate([[v], np.zeros(n - 1)]))
    yield conversions.joint_state(stamp, names, np.zeros(n - 1), np.zeros(n))
    yield conversions.joint_state(stamp, names[1:], np.zeros(n - 1), np.zeros(n - 1))
    yield conversions.joint_state(stamp, (), (), ())
    for stamp in STAMPS:
        yield conversions.joint_state(stamp, names, np.zeros(n), np.zeros(n))


def odometry_messages(g) -> Iterator[Odometry]:
    """Each extreme in the pose's position and orientation and in the twist; odd quaternions."""
    stamp = g.probe.get_clock().now().to_msg()
    for v in EXTREMES:
        for part, field in [("position", f) for f in "xyz"] + [("orientation", f) for f in "xyzw"]:
            msg = conversions.odometry("odom", "base_link", stamp, np.zeros(3), np.zeros(3))
            setattr(getattr(msg.pose.pose, part), field, v)
            yield msg
        for part in ("linear", "angular"):
            for field in "xyz":
                msg = conversions.odometry("odom", "base_link", stamp, np.zeros(3), np.zeros(3))
                setattr(getattr(msg.twist.twist, part), field, v)
                yield msg
    for q in QUATERNIONS:
        msg = conversions.odometry("odom", "base_link", stamp, np.zeros(3), np.zeros(3))
        msg.pose.pose.orientation = Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
        yield msg


class Deliveries:
    """Counts, per topic, the messages the node's executor hands to its subscription callbacks (each wrapped)."""

    def __init__(self, node) -> None:
        self.count: dict[str, int] = {}
        for sub in node.subscriptions:
            self.count[sub.topic_name] = 0
            sub.callback = self._counting(sub.topic_name, sub.callback)

    def _counting(self, topic: str, callback):
        def run(*args: object) -> None:
            self.count[topic] += 1
            callback(*args)
        return run


CHUNK = 5
"""Messages sent before waiting for the node to take them: below the subscriptions' queues of 10, so none is
overwritten however slowly the node's executor runs (a paced sweep without this lost 60 % of them on a loaded
CI machine)."""


def test_extreme_floats_through_every_subscription(robot_config) -> None:
    with warnings.catch_warnings(record=True) as caught, running(
            robot_config, {"localization": True}, localization_topic=LOCALIZATION) as (g, state, send):
        warnings.simplefilter("always")
        t0 = time.monotonic()
        sweeps = [("/whole_body/goal", list(pose_messages(g))), ("/whole_body/base_goal", list(pose_messages(g))),
                  ("/joint_states", list(joint_state_messages(g, robot_config.arm.joint_names))),
                  ("/wheel_states", list(joint_state_messages(g, robot_config.platform.wheel_names))),
                  ("/odom", list(odometry_messages(g))), (LOCALIZATION, list(odometry_messages(g)))]
        state.paused.set()      # every message on these topics is then one of the sweep's
        time.sleep(0.1)
        taken = Deliveries(g.nodes["task_arbitration"])
        sent = 0
        for topic, messages in sweeps:
            start = taken.count[topic]
            for i in range(0, len(messages), CHUNK):
                for msg in messages[i:i + CHUNK]:
                    send.publish(topic, msg)
                target = start + min(i + CHUNK, len(messages))
                g.wait_for(lambda t=topic, n=target: taken.count[t] >= n, 5.0, f"the node to take {topic}")
            sent += len(messages)
            assert taken.count[topic] - start == len(messages), f"{topic}: messages other than the sweep's"
        state.paused.clear()
        time.sleep(0.5)
        t1 = time.monotonic()
        time.sleep(1.0)
        refs = g.probe.since(REFERENCE, t0)
        assert all_finite(refs), "a reference with NaN or inf went out"
        assert len(g.probe.since(REFERENCE, t1)) > 50, "the node stopped publishing (100 Hz expected)"
        assert g._thread.is_alive(), "the executor died"
        # Everything was refused by validation, nothing by the exception guard.
        assert value(g, "callback_errors") == "0", value(g, "last_callback_error")
        assert int(value(g, "rejected_goals")) > 100
        assert int(value(g, "malformed_state_messages")) > 100
        overflow = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
        assert not overflow, overflow[:3]
        # And it is still in working order: a good goal is taken and the reference moves toward it.
        s = send.and_wait("/whole_body/goal", pose_msg(g, [0.9, 0.2, 0.8]), key="goal")
        assert "goal accepted" in s.message
        t2 = time.monotonic()
        g.wait_for(lambda: any(np.abs(r.points[0].velocities).max() > 1e-3 for r in g.probe.since(REFERENCE, t2)),
                   3.0, "the reference to move toward the goal")
        assert sent > 400


@pytest.mark.parametrize("failing", ["checked_goal", "step"])
def test_an_unforeseen_exception_is_caught_counted_and_survived(robot_config, failing) -> None:
    """Fault injection: the planner raises, in the goal callback or in the timer's step. The node logs and counts
    it and says so in the status; the goal it had stays; while the step fails, the reference is held at the
    measured pose at rest (a working step would move it toward the goal); once the fault is gone it plans again."""
    with running(robot_config) as (g, state, send):
        node = g.nodes["task_arbitration"]
        send.and_wait("/whole_body/goal", pose_msg(g, [1.0, 0.3, 0.8]), key="goal")
        goal = value(g, "goal")

        def broken(*_args: object, **_kwargs: object) -> None:
            raise RuntimeError("injected fault")

        original = getattr(node.planner, failing)
        setattr(node.planner, failing, broken)
        t0 = time.monotonic()
        if failing == "checked_goal":
            send.and_wait("/whole_body/goal", pose_msg(g, [1.0, -0.3, 0.8]), key="callback_errors")
        time.sleep(0.5)
        s = status(g)
        assert int(value(g, "callback_errors")) >= 1 and "injected fault" in value(g, "last_callback_error")
        assert s.level == diagnostics.WARN and "callback failed" in s.message
        assert value(g, "goal") == goal
        refs = g.probe.since(REFERENCE, t0)
        assert len(refs) > 20, "the node stopped publishing"
        if failing == "step":
            for r in refs[1:]:
                np.testing.assert_allclose(r.points[0].positions, state.position, atol=1e-12)
                assert not np.any(r.points[0].velocities)
        setattr(node.planner, failing, original)
        time.sleep(0.1)
        errors, t1 = int(value(g, "callback_errors")), time.monotonic()
        g.wait_for(lambda: any(np.abs(r.points[0].velocities).max() > 1e-3 for r in g.probe.since(REFERENCE, t1)),
                   3.0, "the reference to move toward the goal again")
        assert int(value(g, "callback_errors")) == errors, "the fault is gone, so are the errors"
        assert g._thread.is_alive()
