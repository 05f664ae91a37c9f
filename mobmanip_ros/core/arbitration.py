"""Whole-body reference from a TCP goal: null-space task arbitration (paper §3, Eq. 19-28).

Each step solves the tasks twice by priority:

* q_dot_1, TCP first (Eq. 24): R1 = TCP position, then R2 = platform pose,
* q_dot_2, platform first (Eq. 25): R2, then R1,

by one of two formulations (``priority_formulation``): ``successive``, the paper's printed form
(``nullspace.successive_projection_unchecked``: the secondary task only approximately met, so the orders
differ and psi shapes the motion), or ``recursive``, exact task priority (``nullspace.both_orders_unchecked``:
both tasks met when feasible, the orders then coincide and psi matters only where the tasks conflict; one
solve while neither order damps). The paper's is the default: ``experiments formulations`` measures it as good
on slip and within 10 % on a far goal's time (docs/paper-mapping.md §3 item 2),

blended by Eq. 26 with psi from ``criteria.PrioritySwitch``, then two lower
tasks the paper leaves free fill what remains: TCP orientation, then an arm
posture that keeps the four redundant DOF from drifting. (Below the two top
tasks the free space is the same for either order, so they are solved once,
in the null space of the order psi favours.) Task velocities are
proportional to the errors and saturated; the blended actuator velocities are
scaled (never clipped per joint, which would bend the direction) to the
velocity and acceleration limits, then integrated into the reference. The
reference is a kinematic model of the robot started from the measured state:
it does not jump when a goal arrives or is replaced. When a measurement is
given to ``step``, the task errors are taken from the measured TCP and
platform pose instead of the reference's, so the outer loop removes the
steady error the torque loop leaves (a payload the model lacks, say); its
gain is far below the torque loop's bandwidth.

A moving goal (``track``, a trajectory sampled every period) adds its velocities to the task rates
(x_dot = x_dot_d + sat(K e), the usual closed-loop inverse kinematics), so it is followed without lag;
the speed limits bound the error correction only, the trajectory's own rates are its own. The TCP's limit
applies to the arm's own share of the TCP's velocity, the platform's to the platform (the platform's carriage
of the TCP is not the arm's); when they scale the motion, ``PlannerStatus.speed_scale`` says by how much.

If no platform goal is given, one is derived: stay where you are when the
target is within the arm's reach, else face the target and stand off from it
by ``base_standoff`` so that it ends up in front of the arm.

Goals are checked before anything is computed from them: finite, every coordinate and rate within
``MAX_COORDINATE`` (so no product or square the planner forms can overflow), a proper rotation, a
reachable height. ``GoalBounds`` adds what depends on where the platform is now: the workspace bound and
the platform's own body (``KeepOutBox``); the node applies it, the offline loop has no use for it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from mobmanip_ros.core.criteria import (
    CriteriaReading,
    PrioritySwitch,
    SwitchingParameters,
    manipulability_ratio,
    target_distance,
)
from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.kinematics import N_ARM, N_WHEELS, WholeBodyKinematics
from mobmanip_ros.core.nullspace import (
    blend,
    both_orders_unchecked,
    prioritized_solution_unchecked,
    stacked_unchecked,
    successive_projection_unchecked,
)
from mobmanip_ros.core.odometry import arc_step, wrap_angle
from mobmanip_ros.core.robot_model import placement_se3
from mobmanip_ros.core.trajectories import TrajectorySample

REACHED_HYSTERESIS = 2.0
"""A reached goal counts as reached until its errors exceed this many tolerances."""
MAX_COORDINATE = 1e9
"""m, rad, m/s, rad/s: the largest magnitude a goal coordinate or rate (or a measured state) may have. Far
beyond any pose of this robot (1e9 rad of wheel angle is 80 000 km driven), and small enough that the
planner's products and squares (at most ~1e18 here) stay finite: 1.2e308 m once overflowed it to NaN."""
ROTATION_TOLERANCE = 1e-6
"""Largest deviation of R^T R from the identity in a goal's rotation matrix."""
FORMULATIONS = ("successive", "recursive")
"""Eq. 24-25 as printed (Chiaverini's singularity-robust form), or exact recursive task priority."""


class GoalRejected(ValueError):
    """A goal the robot must not try; the message is the reason."""


def bounded_vector(name: str, value: NDArray, size: int) -> NDArray[np.float64]:
    """``value`` as a float vector of ``size``; ``GoalRejected`` if any element is NaN, inf or beyond
    ``MAX_COORDINATE`` (compared element by element, so nothing is computed from a huge value)."""
    array = np.asarray(value, dtype=float).reshape(-1)
    if array.size != size:
        raise GoalRejected(f"{name}: expected {size} values, got {array.size}")
    values = array.tolist()
    # A float sum is finite iff every term is (a sum of terms within the bound cannot overflow): checked in
    # floats first, numpy's checks left to say what is wrong.
    if math.isfinite(sum(values)) and max(map(abs, values), default=0.0) <= MAX_COORDINATE:
        return array
    if not np.isfinite(array).all():
        raise GoalRejected(f"{name} contains NaN or inf")
    if not (np.abs(array) <= MAX_COORDINATE).all():
        raise GoalRejected(f"{name} {array.tolist()} has a magnitude beyond {MAX_COORDINATE:.0e}")
    return array


@dataclass(frozen=True)
class KeepOutBox:
    """The platform's body, a box in base_link (the platform centre on the floor, x forward): |x| <= length/2,
    |y| <= width/2, z <= height, each grown by ``margin``. A TCP goal inside it would drive the arm into the
    platform."""
    length: float      # m, along x
    width: float       # m, along y
    height: float      # m, floor to top face
    margin: float      # m

    def contains(self, point: NDArray, base_pose: NDArray) -> bool:
        """True if ``point`` (odom) lies inside the box of a platform at ``base_pose`` (x, y, yaw)."""
        dx, dy = point[0] - base_pose[0], point[1] - base_pose[1]
        c, s = np.cos(base_pose[2]), np.sin(base_pose[2])
        x, y = c * dx + s * dy, -s * dx + c * dy       # odom -> base_link, rotation by -yaw
        return bool(abs(x) <= self.length / 2 + self.margin and abs(y) <= self.width / 2 + self.margin
                    and point[2] <= self.height + self.margin)


@dataclass(frozen=True)
class GoalBounds:
    """Where goals may lie relative to the platform as it is now. Call after ``WholeBodyPlanner.checked_goal``
    (or on a ``bounded_vector``): the inputs are then bounded and no difference here can overflow."""
    max_distance: float     # m, horizontal distance of a TCP or platform goal from the platform now
    keep_out: KeepOutBox

    def check_distance(self, what: str, point: NDArray, base_now: NDArray) -> None:
        distance = float(np.hypot(point[0] - base_now[0], point[1] - base_now[1]))
        if distance > self.max_distance:
            raise GoalRejected(f"{what} is {distance:.3g} m from the platform; the workspace bound "
                               f"(max_goal_distance) is {self.max_distance:g} m")

    def check_keep_out(self, tcp: NDArray, base_pose: NDArray, where: str) -> None:
        if self.keep_out.contains(tcp, base_pose):
            raise GoalRejected(f"TCP goal {np.round(tcp, 3).tolist()} is inside the platform's body {where} "
                               f"(keep-out box {self.keep_out.length:g} x {self.keep_out.width:g} x "
                               f"{self.keep_out.height:g} m + {self.keep_out.margin:g} m margin)")

    def check(self, goal: Goal, base_now: NDArray) -> None:
        """Raise ``GoalRejected`` if ``goal`` is beyond the workspace bound or puts the TCP inside the platform,
        as it is now or at the goal's platform pose."""
        self.check_distance("TCP goal", goal.position, base_now)
        if goal.base_given:
            self.check_distance("platform goal", goal.base_pose, base_now)
        self.check_keep_out(goal.position, base_now, "at the platform's current pose")
        self.check_keep_out(goal.position, goal.base_pose, "at the goal's platform pose")


@dataclass(frozen=True)
class PlannerParameters:
    tcp_gain: float = 1.5                  # 1/s
    tcp_max_speed: float = 0.25            # m/s
    orientation_gain: float = 1.0          # 1/s
    orientation_max_speed: float = 0.5     # rad/s
    base_gain: float = 0.8                 # 1/s
    base_max_speed: float = 0.4            # m/s
    base_max_yaw_rate: float = 0.4         # rad/s
    posture_gain: float = 0.3              # 1/s
    posture: tuple[float, ...] = ()        # rad; empty: the robot's arm.home_posture (robot.yaml)
    wheel_max_acceleration: float = 8.0    # rad/s^2
    joint_max_acceleration: float = 2.0    # rad/s^2
    velocity_scale: float = 0.5            # fraction of the actuators' velocity limits the reference may use
    position_tolerance: float = 0.003      # m, goal reached
    orientation_tolerance: float = 0.03    # rad
    base_standoff: float = 0.75            # m from platform centre to the target, along the platform's x
    floor_clearance: float = 0.05          # m, lowest allowed TCP height
    switching: SwitchingParameters = field(default_factory=SwitchingParameters)
    priority_formulation: str = "successive"   # one of FORMULATIONS; the paper's (docs/paper-mapping.md §3 item 2)

    def __post_init__(self) -> None:
        if self.priority_formulation not in FORMULATIONS:
            raise ValueError(f"priority_formulation must be one of {FORMULATIONS}, got {self.priority_formulation!r}")


@dataclass(frozen=True)
class Goal:
    position: NDArray[np.float64]          # m, in odom
    rotation: NDArray[np.float64]          # 3x3, in odom
    base_pose: NDArray[np.float64]         # x, y, yaw the platform should reach
    base_given: bool                       # True if the caller fixed the platform goal
    # A moving goal's rates (``WholeBodyPlanner.track``), fed forward into the task velocities:
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))           # m/s
    angular_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))   # rad/s
    base_velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))      # x_dot, y_dot, yaw_dot


@dataclass(frozen=True)
class PlannerStatus:
    state: str                 # idle, moving, reached
    psi: float
    priority: str              # why psi goes where it goes
    mu: float
    tcp_error: float           # m
    orientation_error: float   # rad
    base_error: float          # m
    tcp_distance: float        # D_TCP-M of Eq. 27
    platform_distance: float   # D_C-M of Eq. 27 (from the arm's shoulder)
    primary_residual_1: float  # |J_R1 q_dot_1 - R1_dot|: Eq. 24 keeps the TCP task exact
    primary_residual_2: float  # |J_R2 q_dot_2 - R2_dot|: Eq. 25 keeps the platform task exact
    speed_scale: float = 1.0   # what the speed limits scaled the motion by (1: not at all)


class WholeBodyPlanner:
    """Holds the reference state (wheel angles, arm joints, platform pose and their rates)."""

    def __init__(self, kinematics: WholeBodyKinematics, params: PlannerParameters, velocity_limits: NDArray,
                 arm_position_limits: NDArray) -> None:
        self.kin = kinematics
        self.params = params
        self.velocity_limits = params.velocity_scale * finite_vector("velocity_limits", velocity_limits, 10)
        self.acceleration_limits = np.concatenate([np.full(N_WHEELS, params.wheel_max_acceleration),
                                                   np.full(N_ARM, params.joint_max_acceleration)])
        self.arm_position_limits = finite_vector("arm_position_limits", arm_position_limits, N_ARM)
        self.switch = PrioritySwitch(params.switching)
        cfg = kinematics.model.config
        mount = placement_se3(cfg.arm.mount)
        self._shoulder_in_base = mount.act(np.array([0.0, 0.0, cfg.arm.dh_d[0]]))
        self._reach = float(abs(cfg.arm.dh_a[1]) + abs(cfg.arm.dh_a[2]) + cfg.arm.dh_d[4] + cfg.arm.dh_d[5])
        # Constant per planner: the posture task's target and Jacobian [0, I], J_c of Eq. 1.
        self._posture = finite_vector("posture", params.posture if len(params.posture) else cfg.arm.home_posture,
                                      N_ARM)
        self._posture_jacobian = np.hstack([np.zeros((N_ARM, N_WHEELS)), np.eye(N_ARM)])
        self._forward = kinematics.mecanum.forward_matrix
        self.goal: Goal | None = None
        self.position = np.zeros(10)
        self.velocity = np.zeros(10)
        self.acceleration = np.zeros(10)
        self.base_pose = np.zeros(3)
        self._tcp_time = 0.0
        self._traction = 1.0
        self.status = PlannerStatus("idle", self.switch.psi, "no goal", float("nan"), 0, 0, 0, 0, 0, 0, 0)

    def rebase_wheels(self, wheel_angles: NDArray) -> None:
        """Move the wheels' reference angles to ``wheel_angles``, keeping everything else (a wheel's angle
        itself means nothing; only its tracking does)."""
        self.position[:N_WHEELS] = finite_vector("wheel_angles", wheel_angles, N_WHEELS)

    def reset(self, wheel_angles: NDArray, q_arm: NDArray, base_pose: NDArray) -> None:
        """Start the reference from a measured state, at rest."""
        self.position = np.concatenate([finite_vector("wheel_angles", wheel_angles, N_WHEELS),
                                        finite_vector("q_arm", q_arm, N_ARM)])
        self.base_pose = finite_vector("base_pose", base_pose, 3).copy()
        self.velocity = np.zeros(10)
        self.acceleration = np.zeros(10)

    def shoulder_position(self, base_pose: NDArray) -> NDArray[np.float64]:
        """The arm's shoulder (on joint 1's axis, at DH d_1) in odom for a platform pose (x, y, yaw)."""
        return np.array(self._shoulder(np.asarray(base_pose, dtype=float)))

    def validate(self, position: NDArray, rotation: NDArray) -> None:
        """Raise ``GoalRejected`` for a goal no base pose can reach, or that is not a position and a rotation."""
        if not _plainly_valid(position, rotation):      # the checks one by one, to say what is wrong
            if not (np.all(np.isfinite(position)) and np.all(np.isfinite(rotation))):
                raise GoalRejected("goal contains NaN or inf")
            bounded_vector("goal position", position, 3)
            rotation = np.asarray(rotation, dtype=float)
            # Entries of a rotation are within [-1, 1]: checked first, so that R^T R cannot overflow.
            if (rotation.shape != (3, 3) or not (np.abs(rotation) <= 1.0 + ROTATION_TOLERANCE).all()
                    or np.abs(rotation.T @ rotation - np.eye(3)).max() > ROTATION_TOLERANCE
                    or np.linalg.det(rotation) <= 0):
                raise GoalRejected("goal orientation is not a rotation matrix")
        shoulder_z = self._shoulder_in_base[2]
        low, high = max(self.params.floor_clearance, shoulder_z - 0.95 * self._reach), shoulder_z + 0.95 * self._reach
        if not low <= position[2] <= high:
            raise GoalRejected(f"goal height {position[2]:.3f} m is outside what the arm reaches from any platform "
                               f"pose ({low:.3f} .. {high:.3f} m)")

    def set_goal(self, position: NDArray, rotation: NDArray, base_pose: NDArray | None = None) -> Goal:
        """Accept a new TCP goal (preempting any other); raises ``GoalRejected`` with the reason."""
        goal = self.checked_goal(position, rotation, base_pose)
        self.goal = goal
        self._tcp_time = 0.0
        self.switch.reset()
        self.status = replace(self.status, state="moving")
        return goal

    def track(self, sample: TrajectorySample) -> Goal:
        """Follow a moving goal: the trajectory's pose now, its rates fed forward. Unlike ``set_goal`` the
        priority switch and the motion time carry on (one continuing task, not a new goal each period); the
        motion time restarts whenever the TCP is on its trajectory (``step``)."""
        pose = self.checked_goal(sample.tcp_position, sample.tcp_rotation, sample.base_pose)
        goal = Goal(pose.position, pose.rotation, pose.base_pose, pose.base_given,
                    velocity=bounded_vector("tcp velocity", sample.tcp_velocity, 3),
                    angular_velocity=bounded_vector("tcp angular velocity", sample.tcp_angular_velocity, 3),
                    base_velocity=bounded_vector("base velocity", sample.base_velocity, 3))
        if self.goal is None:
            self.status = replace(self.status, state="moving")
        self.goal = goal
        return goal

    def checked_goal(self, position: NDArray, rotation: NDArray, base_pose: NDArray | None = None) -> Goal:
        """The goal ``set_goal`` would start (its platform goal given or derived), without starting it;
        raises ``GoalRejected`` with the reason."""
        position, rotation = np.asarray(position, float), np.asarray(rotation, float)
        self.validate(position, rotation)
        if base_pose is None:
            return Goal(position, rotation, self._derived_base_goal(position), False)
        base = bounded_vector("platform goal", base_pose, 3)
        shoulder = self.shoulder_position(base)
        if target_distance(shoulder, position) > 0.95 * self._reach:
            raise GoalRejected(f"TCP goal is {target_distance(shoulder, position):.2f} m from the shoulder at the "
                               f"given platform goal; the arm reaches {0.95 * self._reach:.2f} m")
        return Goal(position, rotation, base, True)

    def _derived_base_goal(self, target: NDArray) -> NDArray[np.float64]:
        reach = self.params.switching.reach - self.params.switching.reach_hysteresis
        if target_distance(self.shoulder_position(self.base_pose), target) < reach:
            return self.base_pose.copy()
        heading = float(np.arctan2(target[1] - self.base_pose[1], target[0] - self.base_pose[0]))
        standoff = self.params.base_standoff
        return np.array([target[0] - standoff * np.cos(heading), target[1] - standoff * np.sin(heading), heading])

    def tcp_pose(self) -> pin.SE3:
        """The reference's TCP in odom."""
        return self.kin.tcp_pose(self.base_pose, self.position[N_WHEELS:])

    def _task_rates(self, goal: Goal, tcp: pin.SE3, base_pose: NDArray
                    ) -> tuple[list[float], list[float], tuple[float, float, float]]:
        """x_dot of R1 (TCP position), R2 (platform pose) and the TCP orientation, one after the other, as (the
        moving goal's own rates, the error corrections), and the norms of the errors. (On 3-vectors plain float
        arithmetic is faster than numpy's small calls.)"""
        p = self.params
        (gx, gy, gz), (tx, ty, tz) = goal.position.tolist(), tcp.translation.tolist()
        (bx, by, byaw), (x, y, yaw) = goal.base_pose.tolist(), base_pose.tolist()
        e1 = (gx - tx, gy - ty, gz - tz)
        e2 = (bx - x, by - y)
        e3 = pin.log3(goal.rotation @ tcp.rotation.T).tolist()
        yaw_rate = min(max(p.base_gain * wrap_angle(byaw - yaw), -p.base_max_yaw_rate), p.base_max_yaw_rate)
        # The limits bound how fast errors are corrected; a moving goal's own rates come on top.
        corrections = (_saturate([p.tcp_gain * e for e in e1], p.tcp_max_speed)
                       + _saturate([p.base_gain * e for e in e2], p.base_max_speed) + [yaw_rate]
                       + _saturate([p.orientation_gain * e for e in e3], p.orientation_max_speed))
        feed_forward = goal.velocity.tolist() + goal.base_velocity.tolist() + goal.angular_velocity.tolist()
        return feed_forward, corrections, (math.hypot(*e1), math.hypot(*e2), math.hypot(*e3))

    def step(self, dt: float, measured: tuple[NDArray, NDArray] | None = None, traction: float = 1.0
             ) -> PlannerStatus:
        """Advance the reference by ``dt`` seconds; ``measured`` = (platform pose, arm joints) closes the outer loop.

        ``traction`` k (``core/traction``, 1 = no slip) scales what the wheels do to the platform (Eq. 16 with
        equal slip): the Jacobian in wheel rates is J D, D = diag(k I_4, I_6). The tasks are solved in ground
        terms, with J itself, and the wheel rates found are divided by k: q_dot = D^-1 J^# x_dot. For the
        platform's rows this is pinv(kJ) = pinv(J)/k exactly, and unlike pinv(J D) its damping depends on the
        robot's geometry only: a threshold on sigma_min(J D) would damp a slipping platform's far-from-singular
        Jacobian (at k = 0.2 sigma_min falls from 0.041 to 0.008, below 0.01, and the platform got 68 % of its
        correction). The plan on the ground is the one at full traction; the wheels spin what it takes."""
        if not math.isfinite(dt) or dt <= 0:
            raise ValueError(f"dt must be finite and > 0, got {dt}")
        if not 0.0 < traction <= 1.0:
            raise ValueError(f"traction must lie in (0, 1], got {traction}")
        self._traction = traction
        q_arm = self.position[N_WHEELS:]
        # The Jacobians are taken where the platform is: the reference's own pose drifts from it when the
        # wheels slip, and a wrong heading would send the platform the wrong way.
        base_now = self.base_pose if measured is None else finite_vector("measured base pose", measured[0], 3)
        jacobians = self.kin.task_jacobians_unchecked(base_now, q_arm)
        j1, j12, j3 = jacobians[:3], jacobians[:6], jacobians[6:]      # R1, [R1; R2], the TCP orientation
        mu = manipulability_ratio(j1[:, N_WHEELS:])
        goal = self.goal
        if goal is None:
            wanted = np.zeros(10)
            state, priority, errors, r1, r2, d_tcp, d_c = "idle", "no goal", (0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0
            speed_scale = 1.0
        else:
            q_tcp = q_arm if measured is None else finite_vector("q_arm", measured[1], N_ARM)
            feed_forward, corrections, errors = self._task_rates(goal, self.kin.tcp_pose_unchecked(base_now, q_tcp),
                                                                 base_now)
            rates = np.array([f + c for f, c in zip(feed_forward, corrections, strict=True)])
            x12, x3 = rates[:6], rates[6:]
            if self.params.priority_formulation == "successive":
                # Eq. 24-25 arbitrate the error corrections; a moving goal's own rates (one trajectory for the
                # TCP and the platform, so consistent) are met exactly by the stacked tasks: projected
                # successively, the secondary task would count the primary's share of them twice (the TCP
                # ran v/K ahead of a goal the platform carried, docs/paper-mapping.md §3).
                j12_pinv, n1, free1 = stacked_unchecked(j12)
                n2, free2 = n1, free1
                q1, q2 = successive_projection_unchecked(j12, np.array(corrections[:6]), 3)      # Eq. 24, Eq. 25
                q_ff = j12_pinv @ np.array(feed_forward[:6])
                q1, q2 = q1 + q_ff, q2 + q_ff
            else:
                (q1, n1, free1), (q2, n2, free2) = both_orders_unchecked(j12, x12, 3)
            d_tcp = errors[0]      # Eq. 27: |TCP - target| is the TCP task's error
            d_c = math.dist(self._shoulder(base_now), goal.position.tolist())
            psi = self.switch.update(CriteriaReading(d_tcp, d_c, mu, self._tcp_time), dt)
            # The motion time (criteria): TCP-first time without converging, restarted when D_TCP-M is met.
            converged = d_tcp <= self.params.position_tolerance
            self._tcp_time = 0.0 if converged else self._tcp_time + (dt if psi > 0.5 else 0.0)
            top = q1 if q1 is q2 else blend(psi, q1, q2)     # the same solution when neither order damps
            x4 = self.params.posture_gain * (self._posture - q_arm)
            wanted = prioritized_solution_unchecked([(j3, x3), (self._posture_jacobian, x4)],
                                                    start=(top, n1, free1) if psi >= 0.5 else (top, n2, free2),
                                                    final_projector=False)[0]
            wanted, speed_scale = self._within_speed_limits(wanted, j12, goal)
            misses = (j12 @ q1 - x12 if q1 is q2 else np.concatenate([j1 @ q1, jacobians[3:6] @ q2]) - x12).tolist()
            r1, r2 = math.hypot(*misses[:3]), math.hypot(*misses[3:])     # each order's primary task
            # Hysteresis: a reached goal stays reached until its error doubles, so the state does not flicker.
            scale = REACHED_HYSTERESIS if self.status.state == "reached" else 1.0
            tol, tol_o = scale * self.params.position_tolerance, scale * self.params.orientation_tolerance
            reached = (errors[0] < tol and errors[2] < tol_o and (not goal.base_given or errors[1] < 10 * tol))
            state, priority = ("reached" if reached else "moving"), self.switch.reason
        if traction != 1.0:
            wanted[:N_WHEELS] /= traction       # D^-1: the wheel rates that give the ground motion solved for
        self._integrate(_scale_to(wanted, self.velocity_limits), dt)
        self.status = PlannerStatus(state, self.switch.psi, priority, mu, errors[0], errors[2], errors[1], d_tcp, d_c,
                                    r1, r2, speed_scale)
        return self.status

    def _within_speed_limits(self, wanted: NDArray, j12: NDArray, goal: Goal) -> tuple[NDArray[np.float64], float]:
        """``wanted`` scaled down (direction kept) until the arm's own share of the TCP velocity (the TCP relative
        to the platform: J_R1's arm columns times the arm rates) is no faster than ``tcp_max_speed`` and the
        platform no faster than ``base_max_speed``, each beyond a moving goal's own speed; and the scale. Eq. 24-25
        bound only each task's own rate: uncorrected, the secondary term adds to a task what the primary
        already gives it. The platform's carriage of the TCP is the platform's to limit: capping the TCP's world
        speed below the platform's (0.25 against 0.4 m/s) slowed every far goal, the platform's task with it
        (issue 21 item 2)."""
        p = self.params
        arm = math.hypot(*(j12[:3, N_WHEELS:] @ wanted[N_WHEELS:]).tolist())
        base = math.hypot(*(j12[3:5] @ wanted).tolist())
        allowed_tcp = p.tcp_max_speed + math.hypot(*goal.velocity.tolist())
        allowed_base = p.base_max_speed + math.hypot(*goal.base_velocity[:2].tolist())
        ratio = max(arm / allowed_tcp if allowed_tcp > 0 else 0.0, base / allowed_base if allowed_base > 0 else 0.0)
        return (wanted / ratio, 1.0 / ratio) if ratio > 1.0 else (wanted, 1.0)

    def _shoulder(self, base_pose: NDArray[np.float64]) -> list[float]:
        """``shoulder_position`` of a float vector, as floats."""
        x, y, yaw = base_pose.tolist()
        c, s = math.cos(yaw), math.sin(yaw)
        sx, sy, sz = self._shoulder_in_base.tolist()
        return [x + c * sx - s * sy, y + s * sx + c * sy, sz]

    def _integrate(self, wanted: NDArray, dt: float) -> None:
        change = _scale_to(wanted - self.velocity, self.acceleration_limits * dt)
        self.acceleration = change / dt
        self.velocity = self.velocity + change
        self.position = self.position + self.velocity * dt
        arm = self.position[N_WHEELS:]
        np.minimum(np.maximum(arm, -self.arm_position_limits, out=arm), self.arm_position_limits, out=arm)
        # Eq. 1-2: the platform's body twist from the wheels (scaled by the traction), integrated along its arc.
        vx, vy, omega = (self._forward @ self.velocity[:N_WHEELS]).tolist()
        k = self._traction
        self.base_pose = np.array(arc_step(*self.base_pose.tolist(), k * vx * dt, k * vy * dt, k * omega * dt))


def _plainly_valid(position: NDArray, rotation: NDArray) -> bool:
    """True if ``validate``'s checks of the position and the rotation pass for certain, worked out in floats: a
    float vector of 3 within ``MAX_COORDINATE`` and a 3x3 float matrix with entries within 1 +
    ``ROTATION_TOLERANCE``, R^T R within half the tolerance of I and det R > 1/2 (numpy's own R^T R and det
    differ from these by rounding, far less than those margins). False leaves it to numpy's checks."""
    if not (isinstance(position, np.ndarray) and isinstance(rotation, np.ndarray) and position.shape == (3,)
            and rotation.shape == (3, 3) and position.dtype == rotation.dtype == np.float64):
        return False
    p = position.tolist()
    r = rotation.ravel().tolist()
    if not (math.isfinite(sum(p) + sum(r)) and max(map(abs, p)) <= MAX_COORDINATE
            and max(map(abs, r)) <= 1.0 + ROTATION_TOLERANCE):
        return False
    a, b, c, d, e, f, g, h, i = r
    deviation = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0),
                    abs(c * c + f * f + i * i - 1.0), abs(a * b + d * e + g * h), abs(a * c + d * f + g * i),
                    abs(b * c + e * f + h * i))
    determinant = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return deviation <= 0.5 * ROTATION_TOLERANCE and determinant > 0.5


def _saturate(v: list[float], limit: float) -> list[float]:
    """v scaled down to norm ``limit`` if longer."""
    norm = math.hypot(*v)
    return v if norm <= limit else [x * (limit / norm) for x in v]


def _scale_to(v: NDArray, limits: NDArray) -> NDArray[np.float64]:
    """v scaled uniformly so that |v_i| <= limits_i for all i (keeps its direction)."""
    ratio = float(np.maximum.reduce(np.abs(v) / limits))
    return v / ratio if ratio > 1.0 else v
