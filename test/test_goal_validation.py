"""task_arbitration's goal validation, from outside the node: every kind of bad goal is rejected with its
reason in /whole_body/status and leaves the current goal alone; the goals just inside each bound are taken."""
from __future__ import annotations

import math

import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Quaternion
from test_task_arbitration_harness import (
    STATUS,
    Sender,
    arbitration_graph,
    now_stamp,
    planar_point,
    pose_msg,
    running,
    status,
    value,
)

from mobmanip_ros.ros import diagnostics

pytestmark = pytest.mark.live

BASE = (1.0, -2.0, 0.3)          # the measured platform pose (x, y, yaw): off the origin, turned
BOUND, MARGIN = 10.0, 0.05       # max_goal_distance, keep_out_margin given to the node (m)
MAX = 1.7976931348623157e308
GOAL, BASE_GOAL = "/whole_body/goal", "/whole_body/base_goal"


@pytest.fixture(scope="module")
def node(robot_config):
    """One node for the module: each rejection must leave it as it was, so the cases do not interact."""
    with running(robot_config, {"base": BASE}, max_goal_distance=BOUND, keep_out_margin=MARGIN) as (g, _, send):
        yield g, send


def reachable(x: float = 0.0, y: float = 0.0) -> list[float]:
    """A goal 0.8 m above the floor, (x, y) from the measured platform in odom axes: within the arm's height."""
    return [BASE[0] + x, BASE[1] + y, 0.8]


def in_body(along: float, height: float) -> list[float]:
    """A point ``along`` m forward of the platform centre (base_link x), 0.1 m to its left, ``height`` m up."""
    return planar_point(BASE, along, 0.1, height).tolist()


REJECTED = {
    # id: (topic, message builder (g, robot_config) -> PoseStamped, words of the reason)
    "100 m away": (GOAL, lambda g, r: pose_msg(g, reachable(60.0, 80.0)), "workspace bound"),
    "1e200 away": (GOAL, lambda g, r: pose_msg(g, [1e200, 0.0, 0.8]), "magnitude"),
    "1.2e308 away": (GOAL, lambda g, r: pose_msg(g, [1.2e308, 0.0, 0.8]), "magnitude"),
    "largest float": (GOAL, lambda g, r: pose_msg(g, [-MAX, MAX, 0.8]), "magnitude"),
    "huge height": (GOAL, lambda g, r: pose_msg(g, [BASE[0], BASE[1], 1e300]), "magnitude"),
    "nan": (GOAL, lambda g, r: pose_msg(g, [math.nan, 0.0, 0.8]), "NaN"),
    "stamped 1 h ahead": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), stamp=now_stamp(g, 3600.0)), "future"),
    "stamped 2 s ahead": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), stamp=now_stamp(g, 2.0)), "future"),
    "largest stamp": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), stamp=Time(sec=2**31 - 1, nanosec=999_999_999)),
                      "future"),
    "negative stamp": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), stamp=Time(sec=-5)), "epoch"),
    "stamped a minute ago": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), stamp=now_stamp(g, -60.0)), "ago"),
    # Issue 20: taken as "now" before, so one delayed a minute in transit ran when it arrived.
    "unstamped": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), stamp=Time()), "unstamped"),
    "inside the platform": (GOAL, lambda g, r: pose_msg(g, in_body(0.0, 0.2)), "inside the platform"),
    "just inside its front face": (GOAL, lambda g, r: pose_msg(g, in_body(r.platform.length / 2 + MARGIN - 0.02,
                                                                            0.2)), "inside the platform"),
    "zero quaternion": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)),
                        "unit quaternion"),
    "quaternion of norm 2": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), Quaternion(w=2.0)), "unit quaternion"),
    "huge quaternion": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), Quaternion(x=MAX, y=MAX, z=MAX, w=MAX)),
                        "unit quaternion"),
    "other frame": (GOAL, lambda g, r: pose_msg(g, reachable(0.6), frame="map"), "frame 'map'"),
    "platform goal 100 m away": (BASE_GOAL, lambda g, r: pose_msg(g, [BASE[0] - 100.0, BASE[1], 0.0]),
                                 "workspace bound"),
    "platform goal 1e308 away": (BASE_GOAL, lambda g, r: pose_msg(g, [1e308, 1e308, 0.0]), "magnitude"),
    "platform goal with inf": (BASE_GOAL, lambda g, r: pose_msg(g, [math.inf, 0.0, 0.0]), "NaN or inf"),
    "platform goal stamped ahead": (BASE_GOAL, lambda g, r: pose_msg(g, reachable(1.0), stamp=now_stamp(g, 5.0)),
                                    "future"),
}


@pytest.mark.parametrize("case", list(REJECTED))
def test_bad_goal_is_rejected_with_its_reason(node, robot_config, case) -> None:
    g, send = node
    topic, build, reason = REJECTED[case]
    goal_before, count = value(g, "goal"), int(value(g, "rejected_goals"))
    s = send.and_wait(topic, build(g, robot_config))
    assert int(value(g, "rejected_goals")) == count + 1
    assert reason in s.message and reason in value(g, "last_rejection")
    assert s.level >= diagnostics.WARN, "a fresh rejection is a warning"
    assert value(g, "goal") == goal_before and value(g, "pending_platform_goal") == "none"


def test_goals_just_inside_each_bound_are_taken(robot_config) -> None:
    """The counterparts of the rejections: the same checks let through what lies on their good side."""
    with running(robot_config, {"base": BASE}, max_goal_distance=BOUND, keep_out_margin=MARGIN) as (g, _, send):
        # Within the arm's reach first: the platform stays where it is measured (the far goal would move its
        # reference, and the robot here never follows).
        accepted = [
            pose_msg(g, reachable(0.6), stamp=now_stamp(g, 0.2)),                        # within the clock skew
            pose_msg(g, in_body(robot_config.platform.length / 2 + MARGIN + 0.03, 0.2)),  # in front
            pose_msg(g, in_body(0.0, robot_config.platform.height + MARGIN + 0.05)),    # above it
            pose_msg(g, reachable(0.4), Quaternion(z=math.sin(0.5), w=math.cos(0.5) * (1 + 1e-3))),   # |q| ~ 1
            pose_msg(g, reachable(0.6 * (BOUND - 0.5), 0.8 * (BOUND - 0.5))),            # 9.5 m away
        ]
        for msg in accepted:
            s = send.and_wait(GOAL, msg, key="goal")
            assert "goal accepted" in s.message, s.message
            p = msg.pose.position
            assert value(g, "goal") == " ".join(f"{c:.4f}" for c in (p.x, p.y, p.z))
        assert value(g, "rejected_goals") == "0"


def test_far_platform_goal_while_idle_is_rejected_at_once_and_the_next_goal_is_taken(robot_config) -> None:
    with running(robot_config, {"base": BASE}, max_goal_distance=BOUND) as (g, _, send):
        assert value(g, "state") == "idle"
        s = send.and_wait(BASE_GOAL, pose_msg(g, [BASE[0] + 1000.0, BASE[1], 0.0]))
        assert "platform goal rejected" in s.message and "workspace bound" in s.message
        assert value(g, "pending_platform_goal") == "none"
        s = send.and_wait(GOAL, pose_msg(g, reachable(3.0)), key="goal")
        assert "goal accepted" in s.message and value(g, "rejected_goals") == "1"


def test_goal_incompatible_with_the_pending_platform_goal_clears_it(robot_config) -> None:
    """A platform goal 2 m ahead is kept while idle; a TCP goal out of the arm's reach from there is rejected
    and the platform goal dropped, so the same TCP goal sent again is taken (with a platform goal of its own)."""
    with running(robot_config, {"base": BASE}, max_goal_distance=BOUND) as (g, _, send):
        base_goal = planar_point(BASE, 2.0, 0.0, 0.0)
        send.and_wait(BASE_GOAL, pose_msg(g, base_goal), key="pending_platform_goal")
        assert value(g, "pending_platform_goal").split()[:2] == [f"{base_goal[0]:.4f}", f"{base_goal[1]:.4f}"]
        far = planar_point(BASE, -3.0, 0.0, 0.8)         # 5 m behind the platform goal; the arm reaches < 1 m
        s = send.and_wait(GOAL, pose_msg(g, far))
        assert "incompatible with the pending platform goal" in s.message and "cleared" in s.message
        assert value(g, "pending_platform_goal") == "none" and value(g, "goal") == "none"
        s = send.and_wait(GOAL, pose_msg(g, far), key="goal")
        assert "goal accepted" in s.message and "(given)" not in s.message


def test_goal_inside_the_platform_at_its_platform_goal_is_rejected(robot_config) -> None:
    """Low over the centre of where the platform is to go: outside its body now, inside it then."""
    with running(robot_config, {"base": BASE}, max_goal_distance=BOUND) as (g, _, send):
        send.and_wait(BASE_GOAL, pose_msg(g, planar_point(BASE, 2.0, 0.0, 0.0)), key="pending_platform_goal")
        s = send.and_wait(GOAL, pose_msg(g, planar_point(BASE, 2.0, 0.0, 0.2)))
        assert "inside the platform's body at the goal's platform pose" in s.message
        assert value(g, "pending_platform_goal") == "none"


def test_unmeasured_robot_takes_no_goal() -> None:
    with arbitration_graph() as g:
        g.probe.record(STATUS, DiagnosticArray)
        g.wait_for(lambda: status(g) is not None, 5.0, "a status")
        s = Sender(g).and_wait(GOAL, pose_msg(g, [1.0, 0.0, 0.8]))
        assert "no measured state yet" in s.message
        assert s.level == diagnostics.STALE and value(g, "measured_state") == "waiting"
        assert value(g, "state") == "idle"
