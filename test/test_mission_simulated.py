"""Goals to motion through the deployed controller and planner in simulated time (``sim.supervised_loop``).

The controller (Supervisor, DriveSet and stack from config/hybrid_controller.yaml) and the planner (from
config/task_arbitration.yaml) as the nodes build them, against the fake robot's drives and plant: what
test_closed_loop reached through a live graph on the wall clock, where a loaded machine made it brake on stale
state and miss its deadline. Judged against ground truth (the plant's TCP and platform), the planner's limits
and the paper's null-space identities.
"""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.control.supervisor import ACTIVE
from mobmanip_ros.nodes.task_arbitration import SPECS as PLANNER_SPECS
from mobmanip_ros.ros.controller_parameters import SPECS as CONTROLLER_SPECS
from mobmanip_ros.ros.graph import deployed_parameters
from mobmanip_ros.sim.disturbances import SlipSchedule
from mobmanip_ros.sim.supervised_loop import SupervisedMission

PLANNER = deployed_parameters("task_arbitration", PLANNER_SPECS)
TCP_SPEED_LIMIT, PLATFORM_SPEED_LIMIT = PLANNER["tcp_max_speed"], PLANNER["base_max_speed"]
"""m/s, as config/task_arbitration.yaml gives them: the arm's own share of the TCP's speed, and the platform's."""
ACCELERATION_LIMITS = np.concatenate([np.full(4, PLANNER["wheel_max_acceleration"]),
                                      np.full(6, PLANNER["joint_max_acceleration"])])
"""rad/s^2 per actuator, from the same file."""


def mission(robot_config, robot_layout, **options) -> SupervisedMission:
    """The robot, armed and tracking at rest."""
    m = SupervisedMission(robot_config, robot_layout, deployed_parameters("hybrid_controller", CONTROLLER_SPECS),
                          PLANNER, **options)
    while m.supervisor.mode != ACTIVE:
        assert m.t < 3.0, m.logs
        m.period()
    return m


def settled_tcp(m: SupervisedMission, seconds: float = 0.5) -> np.ndarray:
    """The true TCP's median position over ``seconds`` more (ripple aside)."""
    start = len(m.trace.time)
    while m.trace.time[-1] - m.trace.time[start - 1] < seconds:
        m.period()
    return np.median(m.trace.tcp[start:], axis=0)


@pytest.fixture(scope="module")
def far_goal(robot_config, robot_layout) -> dict:
    m = mission(robot_config, robot_layout)
    start, first = m.fake.plant.tcp_position(), len(m.trace.time)
    goal = start + np.array([1.5, 0.0, -0.1])
    took = m.go_to(goal, 45.0)
    return {"m": m, "goal": goal, "took": took, "settled": settled_tcp(m)} | {
        k: v[first:] for k, v in m.trace.arrays().items()}


def test_a_far_goal_is_reached_by_the_platform_carrying_the_arm(far_goal) -> None:
    assert far_goal["took"] is not None, "not reached and held within 45 s"
    assert np.linalg.norm(far_goal["settled"] - far_goal["goal"]) < 0.005, "the TCP settles within 5 mm (ground truth)"
    travel = np.linalg.norm(far_goal["base"][-1, :2] - far_goal["base"][0, :2])
    assert travel > 1.0, f"the platform must carry the arm (moved {travel:.2f} m)"
    assert set(far_goal["mode"]) == {ACTIVE}, "the controller tracked throughout"


def true_speeds(run: dict) -> tuple[np.ndarray, np.ndarray]:
    """The true TCP's and platform's speeds (m/s), by finite differences of the plant's poses."""
    dt = run["m"].dt
    return (np.linalg.norm(np.diff(run["tcp"], axis=0), axis=1) / dt,
            np.linalg.norm(np.diff(run["base"][:, :2], axis=0), axis=1) / dt)


def test_the_far_goal_keeps_each_primary_task_exact_and_the_reference_smooth(far_goal) -> None:
    """Eq. 24-25: each priority order kept its primary task exact; the reference never stepped beyond the
    acceleration limits; the platform within its speed limit, and moving at speed (so the bound was tested)."""
    assert far_goal["residual"].max() < 1e-6
    m = far_goal["m"]
    steps = np.abs(np.diff(far_goal["velocity"], axis=0))
    assert np.all(steps <= ACCELERATION_LIMITS * m.dt * 1.001 + 1e-9)
    base_speed = true_speeds(far_goal)[1]
    assert 0.5 * PLATFORM_SPEED_LIMIT < base_speed.max() < PLATFORM_SPEED_LIMIT * 1.02, base_speed.max()


def arm_speed(run: dict) -> np.ndarray:
    """The TCP's speed relative to the platform (m/s): its true velocity less the platform's carriage at the TCP
    (v_base + omega x r), by finite differences of the plant's poses."""
    dt = run["m"].dt
    v, twist = np.diff(run["tcp"], axis=0) / dt, np.diff(run["base"], axis=0) / dt
    r = run["tcp"][:-1, :2] - run["base"][:-1, :2]
    carriage = np.column_stack([twist[:, 0] - twist[:, 2] * r[:, 1], twist[:, 1] + twist[:, 2] * r[:, 0],
                                np.zeros(len(r))])
    return np.linalg.norm(v - carriage, axis=1)


def test_the_far_goal_keeps_the_arms_share_of_the_tcp_speed_within_its_limit(far_goal) -> None:
    """tcp_max_speed bounds the arm's own share of the TCP's velocity; the platform's carriage is the platform's
    to limit, so the TCP's world speed may exceed it (docs/paper-mapping.md §3 item 2)."""
    arm = arm_speed(far_goal)
    assert 0.2 * TCP_SPEED_LIMIT < arm.max() < TCP_SPEED_LIMIT * 1.02, arm.max()
    assert true_speeds(far_goal)[0].max() > TCP_SPEED_LIMIT * 1.1, "the platform's carriage is not capped"


def test_a_goal_within_reach_is_reached_mostly_by_the_arm(robot_config, robot_layout) -> None:
    m = mission(robot_config, robot_layout)
    base0 = m.fake.plant.state.base_pose.copy()
    goal = m.fake.plant.tcp_position() + np.array([-0.1, -0.15, -0.1])
    assert m.go_to(goal, 20.0) is not None
    assert np.linalg.norm(settled_tcp(m) - goal) < 0.005
    assert np.linalg.norm(m.fake.plant.state.base_pose[:2] - base0[:2]) < 0.03


def test_slip_costs_the_odometry_not_the_goal_against_it(robot_config, robot_layout) -> None:
    """Wheels slipping by 0.8 from 2 to 4 s: the planner, on wheel odometry, meets the goal as odometry sees it;
    the slip's drift is invisible to the encoders and stays as the true TCP's offset from where odometry puts it
    (what an external localisation would correct)."""
    slip = SlipSchedule(np.full(4, 0.8), [2.0, 4.0])
    m = mission(robot_config, robot_layout, slip=slip.at)
    goal, first = m.fake.plant.tcp_position() + np.array([1.5, 0.0, -0.1]), len(m.trace.time)
    assert m.go_to(goal, 40.0) is not None
    assert m.t > 4.0
    plant = m.fake.plant.state
    drift = float(np.linalg.norm(m.odometry[:2] - plant.base_pose[:2]))
    assert drift > 0.01, "the slip window must have cost the odometry something"
    tcp_by_odometry = m.planner.kin.tcp_pose(m.odometry, plant.q).translation
    assert np.linalg.norm(tcp_by_odometry - goal) < 0.005
    offset = np.linalg.norm(m.fake.plant.tcp_position() - tcp_by_odometry)
    assert abs(np.linalg.norm(m.fake.plant.tcp_position() - goal) - offset) < 0.005
    assert set(m.trace.mode[first:]) == {ACTIVE}, "slip is not a reason to stop tracking"


def tcp_speeds(trace: dict, window: float = 0.1) -> np.ndarray:
    """The true TCP's speed (m/s) over ``window`` s, per period."""
    n = int(round(window / (trace["time"][1] - trace["time"][0])))
    return np.linalg.norm(trace["tcp"][n:] - trace["tcp"][:-n], axis=1) / window


def resumed_speed(robot_config, robot_layout, interrupted: bool) -> float:
    """A goal 0.6 m away, deactivated 1.5 s into it and activated 2 s later if ``interrupted``; the TCP's fastest
    0.1 s from the resumption point (the same instant of the uninterrupted run) until the goal is reached."""
    m = mission(robot_config, robot_layout)
    start = m.fake.plant.tcp_position()
    goal = start + np.array([0.6, 0.3, -0.1])
    m.send_goal(goal)
    m.run_until(m.t + 1.5)
    assert np.linalg.norm(m.fake.plant.tcp_position() - start) > 0.05, "moving"
    if interrupted:
        m.supervisor.deactivate(m.t)
        stopped_by = m.t + 1.0
        m.run_until(m.t + 2.0)
        plant = m.fake.plant.state
        assert not m.planner.velocity.any(), "the reference is at rest while the controller does not track"
        np.testing.assert_allclose(m.planner.position[4:], plant.q, atol=1e-3)
        after = int(np.searchsorted(m.trace.time, stopped_by))
        assert np.linalg.norm(m.trace.tcp[-1] - m.trace.tcp[after]) < 1e-3, "the robot stopped and stayed"
        m.supervisor.activate(m.t)
    resumed = len(m.trace.time)
    assert m.go_to(goal, 20.0) is not None, "the goal is still reached for"
    return float(tcp_speeds({k: v[resumed:] for k, v in m.trace.arrays().items()}).max())


def test_no_lunge_after_deactivate_and_activate_mid_motion(robot_config, robot_layout) -> None:
    """Deactivated mid-goal, the robot stops and the planner holds its reference on the measured pose at rest
    instead of running on; activated again, the TCP sets off from rest no faster than the same goal's
    uninterrupted run moves on from that instant. Before the planner waited for the controller, it lunged at
    0.82 m/s."""
    reference = resumed_speed(robot_config, robot_layout, interrupted=False)
    after = resumed_speed(robot_config, robot_layout, interrupted=True)
    assert after <= reference * 1.05 + 0.01, (after, reference)
