"""The whole-body planner: far and near goals, the null-space identities, continuity, bad goals."""
from __future__ import annotations

import warnings

import numpy as np
import pinocchio as pin
import pytest
from home import HOME

from mobmanip_ros.core.arbitration import GoalBounds, GoalRejected, KeepOutBox, PlannerParameters, WholeBodyPlanner

POSTURE = HOME
DT = 0.004


@pytest.fixture
def planner(kinematics, robot_config) -> WholeBodyPlanner:
    return planner_at_rest(kinematics, robot_config, PlannerParameters())


def planner_at_rest(kinematics, robot_config, params: PlannerParameters) -> WholeBodyPlanner:
    """A planner with the robot's limits and ``params``, at rest at POSTURE with the platform at the origin."""
    p = robot_config.platform
    limits = np.concatenate([np.full(4, p.wheel_velocity_limit), robot_config.arm.velocity_limit])
    planner = WholeBodyPlanner(kinematics, params, limits, robot_config.arm.position_limit)
    planner.reset(np.zeros(4), POSTURE, np.zeros(3))
    return planner


def run(planner, t_max: float):
    history = []
    for _ in range(int(t_max / DT)):
        status = planner.step(DT)
        history.append((status, planner.velocity.copy(), planner.base_pose.copy()))
        if status.state == "reached":
            break
    return history


def test_far_goal_is_reached_with_the_platform_moving(planner, kinematics) -> None:
    start = planner.tcp_pose()
    goal = start.translation + np.array([1.5, 0.0, -0.2])
    planner.set_goal(goal, start.rotation)
    history = run(planner, 20.0)
    assert history[-1][0].state == "reached"
    assert np.linalg.norm(planner.tcp_pose().translation - goal) < 0.005
    assert np.linalg.norm(planner.base_pose[:2]) > 1.0                 # the platform carried the arm
    assert min(h[0].psi for h in history) == 0.0 and history[-1][0].psi == 1.0   # priority handed over
    # Eq. 24/25 identities on the live run: each order keeps its primary task exact.
    assert max(h[0].primary_residual_1 for h in history) < 1e-6
    assert max(h[0].primary_residual_2 for h in history) < 1e-6
    # The reference never jumps: velocity changes stay within the acceleration limits.
    dv = np.abs(np.diff([h[1] for h in history], axis=0))
    assert np.all(dv <= planner.acceleration_limits * DT + 1e-9)


def test_goal_within_reach_is_reached_by_the_arm(planner) -> None:
    start = planner.tcp_pose()
    goal = start.translation + np.array([-0.1, -0.15, -0.1])     # 0.45 m from the shoulder
    planner.set_goal(goal, start.rotation)
    history = run(planner, 10.0)
    assert history[-1][0].state == "reached"
    assert np.linalg.norm(planner.base_pose[:2]) < 0.02                # platform holds its place
    assert np.linalg.norm(planner.position[4:] - POSTURE) > 0.1        # the arm did the work


def test_new_goal_preempts_without_a_jump(planner) -> None:
    start = planner.tcp_pose()
    planner.set_goal(start.translation + np.array([1.0, 0.5, 0.0]), start.rotation)
    run(planner, 2.0)
    v_before = planner.velocity.copy()
    planner.set_goal(start.translation + np.array([-0.5, -0.5, 0.0]), start.rotation)
    planner.step(DT)
    assert np.all(np.abs(planner.velocity - v_before) <= planner.acceleration_limits * DT + 1e-9)


def test_reached_goal_is_held(planner) -> None:
    start = planner.tcp_pose()
    goal = start.translation + np.array([-0.05, 0.0, 0.0])
    planner.set_goal(goal, start.rotation)
    run(planner, 10.0)
    base = planner.base_pose.copy()
    for _ in range(500):                     # the redundant joints may settle; the TCP and platform stay put
        assert planner.step(DT).state == "reached"
        assert np.linalg.norm(planner.tcp_pose().translation - goal) < planner.params.position_tolerance
    np.testing.assert_allclose(planner.base_pose, base, atol=1e-3)


@pytest.mark.parametrize("position, reason", [
    ([np.nan, 0.0, 0.5], "NaN"),
    ([1.0, 0.0, 2.5], "outside what the arm reaches"),
    ([1.0, 0.0, 0.0], "outside what the arm reaches"),     # below the floor clearance
])
def test_bad_goals_rejected_with_reason(planner, position, reason) -> None:
    with pytest.raises(GoalRejected, match=reason):
        planner.set_goal(np.array(position), np.eye(3))
    assert planner.goal is None


def test_platform_goal_out_of_arm_reach_rejected(planner) -> None:
    with pytest.raises(GoalRejected, match="from the shoulder"):
        planner.set_goal(np.array([3.0, 0.0, 0.6]), np.eye(3), base_pose=np.zeros(3))


def straight_line(planner, speed: float):
    """A TCP and platform moving together along +x at ``speed`` (a trajectory with no ramp)."""
    from mobmanip_ros.core.trajectories import TrajectorySample
    tcp0 = planner.tcp_pose()

    def sample(t: float) -> TrajectorySample:
        shift = np.array([speed * t, 0.0, 0.0])
        return TrajectorySample(tcp0.translation + shift, np.array([speed, 0.0, 0.0]), tcp0.rotation, np.zeros(3),
                                shift.copy(), np.array([speed, 0.0, 0.0]))
    return sample


@pytest.mark.parametrize("formulation", ["recursive", "successive"])
def test_moving_goal_is_followed_without_lag_thanks_to_the_feed_forward(kinematics, robot_config,
                                                                         formulation) -> None:
    # Proportional task rates alone would trail a goal moving at v by v / K (0.2 / 1.5 = 133 mm); with the
    # trajectory's velocity fed forward, only the acceleration-limited start leaves an error, which decays.
    # (Eq. 24-25 applied to the feed-forward too led the goal by the same 133 mm: the platform, primary
    # here, carried the TCP and the TCP task added its share again.)
    planner = planner_at_rest(kinematics, robot_config, PlannerParameters(priority_formulation=formulation))
    speed = 0.2
    sample = straight_line(planner, speed)
    errors, psis = [], []
    for k in range(int(10.0 / DT)):
        s = sample(k * DT)
        planner.track(s)
        status = planner.step(DT)
        errors.append(np.linalg.norm(planner.tcp_pose().translation - sample((k + 1) * DT).tcp_position))
        psis.append(status.psi)
    assert max(errors[int(5.0 / DT):]) < 1e-3, max(errors[int(5.0 / DT):])
    assert max(errors) > 0.01                          # the start really was a step in velocity
    assert np.linalg.norm(planner.base_pose[:2] - sample(10.0).base_pose[:2]) < 2e-3
    # The priority switch carries on from period to period: psi moves by at most its rate limit per step.
    steps = np.abs(np.diff(psis))
    assert steps.max() <= planner.params.switching.psi_rate * DT + 1e-12


def test_track_rejects_a_bad_sample_and_keeps_the_goal(planner) -> None:
    sample = straight_line(planner, 0.1)(0.0)
    goal = planner.track(sample)
    bad = type(sample)(sample.tcp_position, np.array([np.nan, 0.0, 0.0]), sample.tcp_rotation, np.zeros(3),
                       sample.base_pose, sample.base_velocity)
    with pytest.raises(ValueError, match="tcp velocity"):
        planner.track(bad)
    assert planner.goal is goal


@pytest.mark.parametrize("position", [[1.2e308, 0.0, 0.6], [-1.7976931348623157e308, 0.0, 0.6], [1e200, 1e200, 0.6],
                                      [0.5, 0.0, 1e300], [np.inf, 0.0, 0.6]])
def test_huge_goal_is_rejected_before_anything_overflows(planner, position) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")            # an overflow on the way would be a RuntimeWarning
        with pytest.raises(GoalRejected, match="magnitude|NaN or inf"):
            planner.set_goal(np.array(position), np.eye(3))
        with pytest.raises(GoalRejected, match="magnitude|NaN or inf"):
            planner.set_goal(planner.tcp_pose().translation, np.eye(3), base_pose=np.array(position))
    assert planner.goal is None


def test_goal_far_but_within_the_coordinate_bound_plans_finite(planner) -> None:
    """1e6 m away (a bounded coordinate): every step stays finite and the speed limits hold."""
    planner.set_goal(np.array([1e6, 0.0, 0.6]), np.eye(3))
    for _ in range(200):
        planner.step(DT)
        assert np.isfinite(planner.position).all() and np.isfinite(planner.velocity).all()
    assert np.all(np.abs(planner.velocity) <= planner.velocity_limits + 1e-12)


@pytest.mark.parametrize("rotation", [2.0 * np.eye(3), np.diag([1.0, 1.0, -1.0]), np.full((3, 3), 1e300),
                                      np.eye(3)[:2]])
def test_goal_orientation_must_be_a_rotation(planner, rotation) -> None:
    with pytest.raises(GoalRejected, match="rotation"):
        planner.set_goal(planner.tcp_pose().translation, rotation)


def test_track_rejects_a_huge_rate(planner) -> None:
    sample = straight_line(planner, 0.1)(0.0)
    bad = type(sample)(sample.tcp_position, np.array([1e300, 0.0, 0.0]), sample.tcp_rotation, np.zeros(3),
                       sample.base_pose, sample.base_velocity)
    with pytest.raises(GoalRejected, match="tcp velocity"):
        planner.track(bad)
    assert planner.goal is None


def body_point(base_pose, x: float, y: float, z: float) -> np.ndarray:
    """Point (x, y, z) of base_link of a platform at base_pose, in odom (rotation by the yaw, then shift)."""
    c, s = np.cos(base_pose[2]), np.sin(base_pose[2])
    return np.array([base_pose[0] + c * x - s * y, base_pose[1] + s * x + c * y, z])


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_keep_out_box_is_the_platform_body_plus_margin(robot_config, yaw) -> None:
    p, margin = robot_config.platform, 0.05
    box = KeepOutBox(p.length, p.width, p.height, margin)
    base = np.array([2.0, -1.0, yaw])
    hx, hy, top = p.length / 2 + margin, p.width / 2 + margin, p.height + margin
    for x, y, z in [(0.0, 0.0, 0.2), (hx - 0.01, hy - 0.01, top - 0.01), (-hx + 0.01, 0.0, 0.0)]:
        assert box.contains(body_point(base, x, y, z), base)
    for x, y, z in [(hx + 0.01, 0.0, 0.2), (0.0, -hy - 0.01, 0.2), (0.0, 0.0, top + 0.01)]:
        assert not box.contains(body_point(base, x, y, z), base)


def test_goal_bounds_distance_and_body(planner, robot_config) -> None:
    p = robot_config.platform
    bounds = GoalBounds(5.0, KeepOutBox(p.length, p.width, p.height, 0.05))
    base_now = np.array([1.0, 1.0, 0.0])
    near = planner.checked_goal(np.array([1.0 + 3.0, 1.0 + 3.9, 0.8]), np.eye(3))     # 4.92 m away
    bounds.check(near, base_now)
    far = planner.checked_goal(np.array([1.0 + 3.0, 1.0 + 4.1, 0.8]), np.eye(3))      # 5.08 m away
    with pytest.raises(GoalRejected, match="workspace bound"):
        bounds.check(far, base_now)
    inside = planner.checked_goal(np.array([1.0, 1.0, 0.2]), np.eye(3))
    with pytest.raises(GoalRejected, match="inside the platform's body at the platform's current pose"):
        bounds.check(inside, base_now)
    # Over the centre of where a given platform goal puts the platform: fine now, inside the body there.
    base_goal = np.array([1.5, 1.0, 0.0])
    over = planner.checked_goal(np.array([1.5 + 0.2, 1.0, 0.2]), np.eye(3), base_pose=base_goal)
    with pytest.raises(GoalRejected, match="at the goal's platform pose"):
        bounds.check(over, np.array([-0.5, 1.0, 0.0]))


def planner_with(kinematics, robot_config, formulation: str, psi: float) -> WholeBodyPlanner:
    """A planner whose priority is held at ``psi`` (1: TCP first, 0: platform first) by its criteria."""
    from dataclasses import replace

    from mobmanip_ros.core.criteria import SwitchingParameters
    reach = 100.0 if psi == 1.0 else 0.01          # every target within reach, or none
    switching = replace(SwitchingParameters(), reach=reach, reach_hysteresis=0.0, mu_max=1e9, psi_rate=1e6)
    return planner_at_rest(kinematics, robot_config,
                           PlannerParameters(switching=switching, priority_formulation=formulation))


def first_velocities(planner: WholeBodyPlanner, offset, base_goal: np.ndarray) -> np.ndarray:
    """The actuator velocities the planner wants in its first step towards a goal ``offset`` from the TCP with
    the platform goal ``base_goal`` (before the acceleration limit, lifted for this step)."""
    start = planner.tcp_pose()
    planner.set_goal(start.translation + np.asarray(offset, float), start.rotation, base_pose=base_goal)
    planner.acceleration_limits = np.full(10, 1e12)
    planner.step(DT)
    return planner.velocity.copy()


def test_with_eq_24_25_psi_decides_the_motion_with_exact_priority_it_does_not(planner, kinematics,
                                                                              robot_config) -> None:
    """A typical far goal (1.5 m ahead, the platform goal derived as the planner derives it): with the paper's
    formulation TCP-first and platform-first move the robot differently; with exact recursive priority both
    orders give the same velocities, so psi changes nothing."""
    far = [1.5, 0.0, -0.2]
    start = planner.tcp_pose()
    base_goal = planner.checked_goal(start.translation + np.array(far), start.rotation).base_pose
    velocities = {(formulation, psi): first_velocities(planner_with(kinematics, robot_config, formulation, psi), far,
                                                       base_goal)
                  for formulation in ("successive", "recursive") for psi in (0.0, 1.0)}
    successive = {psi: velocities["successive", psi] for psi in (0.0, 1.0)}
    recursive = {psi: velocities["recursive", psi] for psi in (0.0, 1.0)}
    difference = np.abs(successive[1.0] - successive[0.0])
    assert difference.max() > 0.05 * np.abs(successive[0.0]).max(), difference
    np.testing.assert_allclose(recursive[1.0], recursive[0.0], atol=1e-9)


@pytest.mark.parametrize("formulation", ["successive", "recursive"])
def test_psi_moves_the_reference_continuously_when_a_criterion_switches(kinematics, robot_config,
                                                                        formulation) -> None:
    """A far goal: the reach criterion switches priority to the TCP on the way and psi ramps at its rate
    limit (Eq. 26 is linear in psi, so the blend moves with it), and the goal is still reached."""
    planner = planner_at_rest(kinematics, robot_config, PlannerParameters(priority_formulation=formulation))
    start = planner.tcp_pose()
    goal = start.translation + np.array([1.5, 0.0, -0.2])
    planner.set_goal(goal, start.rotation)
    psis = []
    for _ in range(int(20.0 / DT)):
        status = planner.step(DT)
        psis.append(status.psi)
        if status.state == "reached":
            break
    assert status.state == "reached"
    psis = np.array(psis)
    assert psis.min() == 0.0 and psis.max() == 1.0, "the criterion switched the priority on the way"
    assert np.abs(np.diff(psis)).max() <= planner.params.switching.psi_rate * DT + 1e-12


def test_goal_checks_decide_as_numpy_does(planner) -> None:
    """``validate`` checks in floats first: near every bound it takes and refuses what numpy's checks do."""
    rng = np.random.default_rng(13)
    tolerance = 1e-6
    taken = refused = 0
    for k in range(3000):
        rotation = pin.exp3(rng.normal(size=3))
        rotation = rotation + rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-8.5, -5.5)      # straddles R^T R ~ I
        if k % 10 == 0:
            rotation = -rotation                                                            # a reflection
        position = np.array([*rng.uniform(-2.0, 2.0, 2), rng.uniform(-0.3, 1.8)])           # some out of reach
        expected = (np.abs(rotation).max() <= 1.0 + tolerance
                    and np.abs(rotation.T @ rotation - np.eye(3)).max() <= tolerance
                    and np.linalg.det(rotation) > 0)
        try:
            planner.validate(position, rotation)
            assert expected, (rotation, position)
            taken += 1
        except GoalRejected as error:
            assert not expected or "height" in str(error), (rotation, position, error)
            refused += 1
    assert taken > 500 and refused > 500


@pytest.mark.parametrize("formulation", ["successive", "recursive"])
def test_slip_leaves_the_plan_on_the_ground_unchanged_and_the_platform_its_full_correction(
        kinematics, robot_config, formulation) -> None:
    """Issue 21 item 1. With traction k the wheels move the platform k times as far (Eq. 16, equal slip), so
    the first step toward a far goal, platform first, must ask the wheels for 1/k times the rates and leave the
    ground motion (platform twist and arm rates) as it is at full traction; and at full traction the platform
    task is met exactly, its rate the saturated correction base_gain * e (the platform's Jacobian is far from
    singular: sigma_min 0.041). Before, the threshold on sigma_min saw the scaled Jacobian and damped it: at
    k = 0.2 the platform got 68 % of its correction."""
    far, goal_base = [1.5, 0.0, -0.2], np.array([1.2, 0.0, 0.0])
    def first_step(k: float) -> np.ndarray:
        planner = planner_with(kinematics, robot_config, formulation, psi=0.0)
        start = planner.tcp_pose()
        planner.set_goal(start.translation + np.asarray(far), start.rotation, base_pose=goal_base)
        planner.acceleration_limits = np.full(10, 1e12)
        planner.velocity_limits = np.full(10, 1e12)
        planner.step(DT, traction=k)
        return planner.velocity.copy()
    full = first_step(1.0)
    params = PlannerParameters()
    correction = min(params.base_gain * goal_base[0], params.base_max_speed)
    platform = kinematics.mecanum.forward_matrix @ full[:4]            # base at yaw 0: body = world
    np.testing.assert_allclose(platform, [correction, 0.0, 0.0], atol=1e-9)
    for k in (0.05, 0.1, 0.2, 0.5):
        slipping = first_step(k)
        np.testing.assert_allclose(k * slipping[:4], full[:4], rtol=1e-9, atol=1e-12, err_msg=f"wheels, k={k}")
        np.testing.assert_allclose(slipping[4:], full[4:], rtol=1e-9, atol=1e-12, err_msg=f"arm, k={k}")


def test_a_goal_at_the_home_posture_s_distance_starts_tcp_first(planner) -> None:
    """Issue 21 item 3a at the planner: every §5 run starts with its target at the home TCP, 0.605 m from the
    shoulder, inside the reach band; psi (0 at start) ramps at psi_rate toward TCP first from the first step."""
    start = planner.tcp_pose()
    planner.set_goal(start.translation + np.array([0.02, 0.0, 0.0]), start.rotation)
    psis = [planner.step(DT).psi for _ in range(50)]
    d_c = planner.status.platform_distance
    assert 0.6 < d_c < 0.7, d_c
    np.testing.assert_allclose(psis, np.minimum(DT * planner.params.switching.psi_rate * np.arange(1, 51), 1.0),
                               atol=1e-12)


def follow(planner, sample, seconds: float) -> list[float]:
    psis = []
    for _ in range(int(seconds / 0.02)):
        planner.track(sample)
        psis.append(planner.step(0.02).psi)
    return psis


def test_a_trajectory_the_tcp_follows_keeps_tcp_first_beyond_the_motion_time(kinematics, robot_config) -> None:
    """Issue 21 item 3b-c: the motion-time criterion counts TCP-first time while D_TCP-M (Eq. 27) exceeds the
    tolerance. A goal tracked within it (here a trajectory sample held at a reachable pose) stays TCP first for
    three times max_tcp_time once reached; before, the counter ran through the whole trajectory and after 20 s
    the platform led for good (psi < 0.5 for 93-97 % of the full-length §5 runs). A goal the TCP does not meet within
    max_tcp_time is still handed over."""
    from mobmanip_ros.core.criteria import SwitchingParameters
    from mobmanip_ros.core.trajectories import TrajectorySample
    switching = SwitchingParameters(max_tcp_time=1.0)
    planner = planner_at_rest(kinematics, robot_config, PlannerParameters(switching=switching))
    start = planner.tcp_pose()
    held = TrajectorySample(start.translation + np.array([0.05, 0.0, 0.0]), np.zeros(3), start.rotation,
                            np.zeros(3), np.zeros(3), np.zeros(3))
    psis = np.array(follow(planner, held, 6 * switching.max_tcp_time))
    assert planner.status.tcp_error < planner.params.position_tolerance
    assert psis[len(psis) // 2:].min() == 1.0, "TCP first for the last 3 x max_tcp_time"
    # 0.21 m toward the shoulder with the platform goal fixed where it is: the arm's error decays at tcp_gain
    # and is still 20 mm after max_tcp_time.
    planner.set_goal(start.translation + np.array([-0.15, 0.15, 0.0]), start.rotation, base_pose=np.zeros(3))
    traced = []
    for _ in range(int(3 * switching.max_tcp_time / 0.02)):
        traced.append(planner.step(0.02))
    over = [s for s in traced if "too long" in s.priority]
    assert over and over[0].tcp_error > planner.params.position_tolerance, "the motion time handed it over"
