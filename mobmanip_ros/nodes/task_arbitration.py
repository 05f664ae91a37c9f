"""``task_arbitration``: goal poses -> the whole-body reference, by null-space task arbitration (§3).

Subscribes whole_body/goal (geometry_msgs/PoseStamped, the TCP target in ``odom``),
the optional whole_body/base_goal (platform x, y, yaw), the measured state, and
optionally an external localisation (``localization_topic``, nav_msgs/Odometry):
with it the planner closes its outer loop on that pose and estimates the
wheels' traction against the wheel odometry (``core/traction``), so slip is
compensated instead of drifting;
steps the planner on every arm sample (/joint_states, which comes at the
control rate: the reference follows the freshest state, and no timer wakes
the node in between) and publishes /whole_body/reference (one-point
JointTrajectory of all 10 actuators), /tcp_pose at ``tcp_pose_rate`` (the TCP
from the measured state), and /whole_body/status (DiagnosticArray: goal state, psi, mu,
distances, active priority, rejections, loop health). A new goal preempts the
old one; a reached goal is held; a bad goal is rejected with its reason and
the robot keeps doing what it did.

The planner moves the reference only while the controller tracks it
(``controller_tracking_topic``, std_msgs/Bool, True and fresher than
``controller_tracking_timeout``). Otherwise, and on the first fresh state
after stale state, the reference is re-seeded every step from the measured
pose at rest and published, so the controller arms on where the robot is and
motion restarts from there within the planner's limits (no lunge); the goal
is kept.

Goals are checked before anything is computed from them: frame, stamp (not
older than ``max_goal_age``, not ahead of the clock by more than
``max_goal_future``; an unstamped goal is refused, as its age cannot be judged:
the middleware's source timestamp would do, but rclpy's EventsExecutor, which
the nodes spin on, cannot hand message info to a callback), a unit quaternion, finite and bounded coordinates,
reachable height (``WholeBodyPlanner.checked_goal``), within
``max_goal_distance`` of the platform and outside the platform's body
(``GoalBounds``). A platform goal beyond the workspace bound is rejected at
once; one that is kept for the next TCP goal is cleared when that goal is
incompatible with it. No callback lets an exception out: an unexpected one
is logged (throttled), counted in the status, and the node carries on (the
planner step holds the reference at the measured pose).
"""
from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.control.loop_health import LoopMonitor
from mobmanip_ros.control.planning import PlannerFeed, planner_from_parameters
from mobmanip_ros.core.arbitration import (
    GoalBounds,
    GoalRejected,
    KeepOutBox,
    PlannerParameters,
    bounded_vector,
)
from mobmanip_ros.core.criteria import SwitchingParameters
from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.traction import TractionEstimator
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.parameters import REALTIME_SPEC, ParameterSpec, config_path, declare
from mobmanip_ros.ros.state_cache import StateCache, unit_quaternion

P = PlannerParameters()
S = SwitchingParameters()
SPECS = [
    REALTIME_SPEC,
    ParameterSpec("robot_config", "", "robot description YAML; empty: the package's config/robot.yaml"),
    ParameterSpec("control_rate", 250.0, "rate of the arm samples the planner steps on (Hz): its period is the "
                  "planner's time step", 1.0, 2000.0),
    ParameterSpec("status_rate", 10.0, "rate of /whole_body/status and of the stale-state check (Hz)", 0.1, 100.0),
    ParameterSpec("tcp_pose_rate", 50.0, "largest rate of /tcp_pose (Hz; at most one per planner step)", 0.1, 2000.0),
    ParameterSpec("odom_frame", "odom", "the only frame goals are accepted in"),
    ParameterSpec("max_goal_age", 5.0, "goals stamped longer ago than this (s) are rejected; 0 = no check",
                  0.0, 3600.0),
    ParameterSpec("max_goal_future", 0.5, "goals stamped further ahead of the node's clock than this (s, the "
                  "clock skew tolerated) are rejected", 0.0, 60.0),
    ParameterSpec("max_goal_distance", 10.0, "workspace bound: largest horizontal distance (m) of a TCP or "
                  "platform goal from the platform's current position", 0.1, 1000.0),
    ParameterSpec("keep_out_margin", 0.05, "margin (m) around the platform's body (robot.yaml length x width x "
                  "height about base_link) inside which TCP goals are rejected", 0.0, 1.0),
    ParameterSpec("rejection_warn_time", 3.0, "the status stays WARN this long (s) after a rejected goal or a "
                  "failed callback", 0.0, 600.0),
    ParameterSpec("controller_tracking_topic", topics.TRACKING, "std_msgs/Bool, True while the "
                  "controller tracks the reference: the planner moves the reference only then, else holds it at "
                  "the measured pose; empty: do not wait for a controller (excitation and test set-ups)"),
    ParameterSpec("controller_tracking_timeout", 0.5, "a tracking message older than this (s) counts as "
                  "not tracking", 0.01, 10.0),
    ParameterSpec("max_state_age", 0.1, "measured state older than this (s) pauses the reference", 0.001, 10.0),
    ParameterSpec("resync_threshold", 0.2, "reference-to-measurement gap (rad, m) that restarts the reference "
                  "from the measurement", 0.001, 10.0),
    ParameterSpec("tcp_gain", P.tcp_gain, "TCP position task gain (1/s)", 0.0, 100.0),
    ParameterSpec("tcp_max_speed", P.tcp_max_speed, "TCP speed limit (m/s)", 0.0, 5.0),
    ParameterSpec("orientation_gain", P.orientation_gain, "TCP orientation task gain (1/s)", 0.0, 100.0),
    ParameterSpec("orientation_max_speed", P.orientation_max_speed, "TCP angular speed limit (rad/s)", 0.0, 10.0),
    ParameterSpec("base_gain", P.base_gain, "platform pose task gain (1/s)", 0.0, 100.0),
    ParameterSpec("base_max_speed", P.base_max_speed, "platform speed limit (m/s)", 0.0, 5.0),
    ParameterSpec("base_max_yaw_rate", P.base_max_yaw_rate, "platform yaw-rate limit (rad/s)", 0.0, 10.0),
    ParameterSpec("posture_gain", P.posture_gain, "arm posture task gain (1/s)", 0.0, 100.0),
    ParameterSpec("posture", list(P.posture), "arm posture the redundancy is drawn to (rad), each joint within "
                  "its position limit of robot.yaml; empty: robot.yaml's arm.home_posture", -2 * math.pi, 2 * math.pi,
                  length=6, array_of=float, empty_allowed=True),
    ParameterSpec("wheel_max_acceleration", P.wheel_max_acceleration, "wheel reference acceleration limit (rad/s^2)",
                  0.0, 1000.0),
    ParameterSpec("joint_max_acceleration", P.joint_max_acceleration, "joint reference acceleration limit (rad/s^2)",
                  0.0, 1000.0),
    ParameterSpec("velocity_scale", P.velocity_scale, "fraction of the actuators' velocity limits to use", 0.01, 1.0),
    ParameterSpec("position_tolerance", P.position_tolerance, "TCP position error that counts as reached (m)",
                  1e-5, 1.0),
    ParameterSpec("orientation_tolerance", P.orientation_tolerance, "TCP orientation error counted as reached (rad)",
                  1e-5, 3.2),
    ParameterSpec("base_standoff", P.base_standoff, "platform-to-target distance of a derived platform goal (m)",
                  0.0, 5.0),
    ParameterSpec("priority_formulation", P.priority_formulation, "Eq. 24-25: successive (the paper's printed "
                  "successive null-space projection) or recursive (exact task priority)"),
    ParameterSpec("reach", S.reach, "shoulder-to-target distance under which the TCP task leads (m)", 0.05, 2.0),
    ParameterSpec("reach_hysteresis", S.reach_hysteresis, "hysteresis of the reach criterion (m)", 0.0, 1.0),
    ParameterSpec("mu_max", S.mu_max, "manipulability ratio over which the platform leads", 1.0, 1e9),
    ParameterSpec("mu_hysteresis", S.mu_hysteresis, "hysteresis of the manipulability criterion", 0.0, 1e9),
    ParameterSpec("max_tcp_time", S.max_tcp_time, "TCP-first time after which the platform leads (s)", 0.1, 3600.0),
    ParameterSpec("psi_rate", S.psi_rate, "largest change of psi per second", 0.01, 100.0),
    ParameterSpec("localization_topic", "", "nav_msgs/Odometry of an external localisation (pose in odom_frame, "
                  "body twist); given, the planner closes its loop on it and estimates the wheels' traction; "
                  "empty: wheel odometry alone"),
    ParameterSpec("traction_time_constant", 0.3, "low-pass time constant of the traction estimate (s)", 0.001, 10.0),
]


TRACKING_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""QoS of the controller's tracking flag (latched: a late subscriber gets the current value)."""
AHEAD_PERIODS = 0.5
"""Periods the planner's time may run ahead of the clock before an arm sample is skipped."""
MAX_LAG_PERIODS = 10.0
"""Periods the planner's time may lag the clock and still catch up (the state subscription's queue depth)."""
STALE_STATE = "measured state stale: reference paused"
ERROR_LOG_PERIOD = 1.0
"""s between two log lines about failed callbacks (every failure is counted)."""


def check_posture(posture: list[float], limits: np.ndarray) -> None:
    """``ConfigError`` naming the parameter if a posture joint lies beyond its position limit (robot.yaml)."""
    beyond = [i for i, (q, limit) in enumerate(zip(posture, limits, strict=True)) if not abs(q) <= limit]
    if beyond:
        raise ConfigError(f"task_arbitration: parameter posture = {posture} is not allowed: joint(s) {beyond} "
                          f"beyond the arm's position limits +-{np.round(limits, 4).tolist()} (robot.yaml)")


def rounded(values: np.ndarray) -> list[float]:
    return np.round(values, 3).tolist()


class TaskArbitration(Node):
    NODE_NAME = "task_arbitration"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.params = declare(self, SPECS)
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        posture = list(p["posture"]) or robot.arm.home_posture.tolist()
        check_posture(posture, robot.arm.position_limit)
        self.names = robot.actuator_names
        pl = robot.platform
        self.planner = planner_from_parameters(robot, p, np.asarray(posture, float))
        self.kinematics = self.planner.kin
        self.feed = PlannerFeed(self.planner, p["resync_threshold"])
        self.bounds = GoalBounds(p["max_goal_distance"],
                                 KeepOutBox(pl.length, pl.width, pl.height, p["keep_out_margin"]))
        self._callback_errors = 0
        self._last_error, self._error_at = "none", -math.inf
        self.state = StateCache(self, pl.wheel_names, robot.arm.joint_names, with_odometry=True,
                                localization_topic=p["localization_topic"], guard=self._guarded,
                                on_arm=self._guarded("planner step", self._step, self._hold_after_error))
        self._localized = bool(p["localization_topic"])
        self.traction = TractionEstimator(pl.half_wheelbase + pl.half_track, p["traction_time_constant"])
        self.loop = LoopMonitor(p["control_rate"])
        self._initialized = False
        self._stale = False
        self._base_now: np.ndarray | None = None     # the measured platform pose of the latest step
        self._tracking: tuple[bool, float] | None = None     # (controller tracks, monotonic receive time)
        self._holding: str | None = None     # why the reference is held at the measured pose; None: planning
        self._pending_base: np.ndarray | None = None
        self._last_event = "no goal yet"
        self._rejections = 0
        self._last_rejection, self._rejected_at = "none", -math.inf
        self._dt = 1.0 / p["control_rate"]
        self._planned_to: float | None = None     # the monotonic instant the planner's time has reached
        self._tcp_pose_period, self._tcp_pose_at = 1.0 / p["tcp_pose_rate"], -math.inf
        self._references = conversions.ReferenceStream(self.names)
        self._ref_pub = self.create_publisher(JointTrajectory, topics.REFERENCE, 10)
        self._tcp_pub = self.create_publisher(PoseStamped, topics.TCP_POSE, 10)
        self._status_pub = self.create_publisher(DiagnosticArray, topics.STATUS, 10)
        self._diagnostics_pub = diagnostics.publisher(self)
        self.create_subscription(PoseStamped, topics.GOAL, self._guarded(topics.GOAL, self._on_goal), 10)
        self.create_subscription(PoseStamped, topics.BASE_GOAL, self._guarded(topics.BASE_GOAL, self._on_base_goal),
                                 10)
        self._tracking_sub = None
        if topic := p["controller_tracking_topic"]:
            self._tracking_sub = self.create_subscription(Bool, topic, self._guarded(topic, self._on_tracking),
                                                          TRACKING_QOS)
        self.create_timer(1.0 / p["status_rate"], self._guarded("status", self._status_tick))

    # -- exception guard -----------------------------------------------------------------------------------------
    def _guarded(self, name: str, callback: Callable[..., None],
                 on_error: Callable[[], None] | None = None) -> Callable[..., None]:
        """``callback`` that cannot raise: an exception is logged (throttled) with its reason and counted, then
        ``on_error`` runs, guarded the same way."""
        def run(*args: Any) -> None:
            try:
                callback(*args)
            except Exception as exc:  # noqa: BLE001 - no input may stop the node
                self._failed(name, exc)
                if on_error is not None:
                    try:
                        on_error()
                    except Exception as again:  # noqa: BLE001
                        self._failed(f"{name}, holding after it", again)
        return run

    def _failed(self, name: str, exc: Exception) -> None:
        self._callback_errors += 1
        self._last_error, self._error_at = f"{name}: {type(exc).__name__}: {exc}", time.monotonic()
        self.get_logger().error(f"callback failed ({self._callback_errors} so far), the node carries on: "
                                f"{self._last_error}", throttle_duration_sec=ERROR_LOG_PERIOD)

    # -- goals ---------------------------------------------------------------------------------------------------
    def _check_header(self, msg: PoseStamped) -> None:
        if msg.header.frame_id != self.params["odom_frame"]:
            raise GoalRejected(f"frame {msg.header.frame_id!r} is not {self.params['odom_frame']!r} "
                               "(no tf here to transform it)")
        stamp = conversions.seconds_from_stamp(msg.header.stamp)    # int32 s + uint32 ns: always finite
        if stamp < 0:
            raise GoalRejected(f"goal stamp {stamp:.9g} s is before the clock's epoch")
        if stamp == 0:
            raise GoalRejected("unstamped (header.stamp 0): its age cannot be judged, so a goal delayed in transit "
                               "would run late; stamp it (ros2 topic pub: '{header: {stamp: now, frame_id: odom}}')")
        age = self.get_clock().now().nanoseconds * 1e-9 - stamp
        if -age > self.params["max_goal_future"]:
            raise GoalRejected(f"goal stamped {-age:.3g} s in the future (max_goal_future "
                               f"{self.params['max_goal_future']} s of clock skew)")
        if self.params["max_goal_age"] > 0 and age > self.params["max_goal_age"]:
            raise GoalRejected(f"goal stamped {age:.1f} s ago (max_goal_age {self.params['max_goal_age']} s)")

    @staticmethod
    def _pose(msg: PoseStamped, what: str) -> pin.SE3:
        """The message's pose; ``GoalRejected`` unless its orientation is a unit quaternion."""
        o = msg.pose.orientation
        if not unit_quaternion(o):
            raise GoalRejected(f"{what} orientation ({o.x:.6g}, {o.y:.6g}, {o.z:.6g}, {o.w:.6g}) is not a unit "
                               "quaternion")
        return conversions.se3_from_pose(msg.pose)

    def _reject(self, what: str, reason: str) -> None:
        self._rejections += 1
        self._last_rejection = self._last_event = f"{what} rejected: {reason}"
        self._rejected_at = time.monotonic()
        self.get_logger().warning(self._last_event)

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            self._check_header(msg)
            target = self._pose(msg, "goal")
            if self._base_now is None:
                raise GoalRejected("no measured state yet")
            goal = self.planner.checked_goal(target.translation, target.rotation)
            self.bounds.check(goal, self._base_now)
        except GoalRejected as exc:
            self._reject("goal", str(exc))
            return
        pending, self._pending_base = self._pending_base, None
        if pending is not None:
            try:
                goal = self.planner.checked_goal(target.translation, target.rotation, pending)
                self.bounds.check(goal, self._base_now)
            except GoalRejected as exc:
                self._reject("goal", f"incompatible with the pending platform goal {rounded(pending)}, which is "
                             f"cleared: {exc}")
                return
        goal = self.planner.set_goal(target.translation, target.rotation, pending)
        self._last_event = (f"goal accepted: TCP {rounded(goal.position)}, platform "
                            f"{rounded(goal.base_pose)}{' (given)' if goal.base_given else ''}")
        self.get_logger().info(self._last_event)

    def _on_base_goal(self, msg: PoseStamped) -> None:
        try:
            self._check_header(msg)
            pose = self._pose(msg, "platform goal")
            base = bounded_vector("platform goal", [pose.translation[0], pose.translation[1],
                                                    pin.rpy.matrixToRpy(pose.rotation)[2]], 3)
            if self._base_now is None:
                raise GoalRejected("no measured state yet")
            self.bounds.check_distance("platform goal", base, self._base_now)
            goal = self.planner.goal
            if goal is not None and self.planner.status.state != "reached":
                self.bounds.check(self.planner.checked_goal(goal.position, goal.rotation, base), self._base_now)
                self.planner.set_goal(goal.position, goal.rotation, base)
                self._last_event = f"platform goal {rounded(base)} applied to the current goal"
            else:
                self._pending_base = base
                self._last_event = f"platform goal {rounded(base)} kept for the next TCP goal"
        except GoalRejected as exc:
            self._reject("platform goal", str(exc))
            return
        self.get_logger().info(self._last_event)

    def _on_tracking(self, msg: Bool) -> None:
        self._tracking = (bool(msg.data), time.monotonic())

    def _not_tracking(self) -> str | None:
        """Why the controller does not track the reference now; None when it does (or none is waited for)."""
        if self._tracking_sub is None:
            return None
        timeout = self.params["controller_tracking_timeout"]
        if self._tracking is None or time.monotonic() - self._tracking[1] > timeout:
            detail = f" (no word on {self._tracking_sub.topic_name} within {timeout} s)"    # resolved name
        elif not self._tracking[0]:
            detail = ""
        else:
            return None
        return f"controller not tracking{detail}: reference held at the measured pose"

    # -- cycle ---------------------------------------------------------------------------------------------------
    def _measured(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(actuator positions, platform pose): the pose from the external localisation when one is configured."""
        now = time.monotonic()
        if self.state.oldest_age(now, True, self._localized) > self.params["max_state_age"]:
            return None
        actuators = self.state.actuators()
        if actuators is None:
            return None
        return actuators[0], self.state.localization.value[0] if self._localized else self.state.odom.value

    def _check_stale(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The measured state, or None after marking it stale (once it was fresh)."""
        measured = self._measured()
        if measured is None and self._initialized and not self._stale:
            self._stale = True
            self.get_logger().warning(STALE_STATE)
        return measured

    def _step(self) -> None:
        """One cycle on a new arm sample. Each step advances the planner one period; its time must not run ahead
        of the clock, so a sample is skipped while the planner is more than AHEAD_PERIODS ahead (samples faster
        than control_rate, a second publisher). Behind the clock, the queued samples of a stall catch it up, as
        a timer's missed periods did; beyond MAX_LAG_PERIODS behind, the planner's time restarts at the clock."""
        now = time.monotonic()
        if self._planned_to is not None and self._planned_to > now + AHEAD_PERIODS * self._dt:
            return
        behind = self._planned_to is None or self._planned_to < now - MAX_LAG_PERIODS * self._dt
        self._planned_to = (now if behind else self._planned_to) + self._dt
        self.loop.tick(now)
        measured = self._check_stale()
        if measured is None:
            return
        position, base = measured
        self._base_now = base
        hold = self._not_tracking()
        restart = not self._initialized or self._stale
        if self._stale:
            self._last_event = "measured state fresh again: reference restarted from it"
            self.get_logger().info(self._last_event)
        self._initialized, self._stale = True, False
        if hold != self._holding:     # rclpy wants one severity per call site: two calls
            if hold is None:
                self.get_logger().info("controller tracking: the reference moves on from the measured pose")
            else:
                self.get_logger().warning(hold)
            self._holding = hold
        # Eq. 24-26 from the measured state, re-seeded on it at start, after stale state and while the controller
        # does not track (so that when it does, motion starts from where the robot is): control.planning.
        gap = self.feed.period(self._dt, position, base, hold is None, restart, self._traction)
        if gap is not None:
            self.get_logger().warning(f"reference {gap:.3f} from the measured arm or platform: restarted from it",
                                      throttle_duration_sec=1.0)
        self._publish_reference(position, base)

    def _traction(self) -> float:
        """The wheels' traction against an external localisation (1 without one)."""
        if not self._localized:
            return 1.0
        return self.traction.update(self.state.localization.value[1], self.state.odom_twist, self._dt)

    def _publish_reference(self, position: np.ndarray, base: np.ndarray) -> None:
        """The reference, stamped when it is sent (its age) with the instant it is for in time_from_start: the
        planner's time, a period past the sample it stepped on (more when it catches up); the controller compares
        it with its state there."""
        stamp = self.get_clock().now().to_msg()
        lead = 0.0 if self._planned_to is None else self._planned_to - time.monotonic()
        self._ref_pub.publish(self._references.message(stamp, self.planner.position, self.planner.velocity,
                                                       self.planner.acceleration, lead))
        now = time.monotonic()
        if now - self._tcp_pose_at >= self._tcp_pose_period:
            self._tcp_pose_at = now
            self._tcp_pub.publish(conversions.pose_stamped(self.params["odom_frame"], stamp,
                                                           self.kinematics.tcp_pose(base, position[4:])))

    def _hold_after_error(self) -> None:
        """After a failed planner step: the reference at rest at the measured pose, if there is one."""
        measured = self._measured()
        if measured is not None:
            position, base = measured
            self.feed.hold(position, base)
            self._publish_reference(position, base)

    def _status_tick(self) -> None:
        """The stale-state check (no arm sample means no step to notice it), then the status."""
        self._check_stale()
        self._publish_status()

    def _publish_status(self) -> None:
        """Level from the state now: STALE without fresh measurements, WARN while the reference is held, the loop
        misses its rate, or for ``rejection_warn_time`` after a rejection or a failed callback."""
        now = time.monotonic()
        report = self.loop.report(now)
        recent = self.params["rejection_warn_time"]
        conditions: list[tuple[bytes, str]] = []
        if not self._initialized:
            conditions.append((diagnostics.STALE, "waiting for measured state"))
        elif self._stale:
            conditions.append((diagnostics.STALE, STALE_STATE))
        elif self._holding is not None:
            conditions.append((diagnostics.WARN, self._holding))
        if report.missing:
            conditions.append((diagnostics.WARN, report.summary()))
        if now - self._error_at < recent:
            conditions.append((diagnostics.WARN, f"callback failed: {self._last_error}"))
        levels = [diagnostics.OK] + [level for level, _ in conditions]
        if now - self._rejected_at < recent:
            levels.append(diagnostics.WARN)
        s = self.planner.status
        goal = self.planner.goal
        tracking = ("not required" if not self.params["controller_tracking_topic"]
                    else "no" if self._not_tracking() else "yes")
        message = "; ".join([text for _, text in conditions] + [self._last_event])
        status = diagnostics.array(self.get_clock().now().to_msg(), diagnostics.status(
            diagnostics.task_name(self, "planner"), max(levels), message,
            state=s.state, psi=f"{s.psi:.3f}", priority=s.priority,
            mu=f"{s.mu:.2f}", tcp_error=f"{s.tcp_error:.5f}", orientation_error=f"{s.orientation_error:.4f}",
            base_error=f"{s.base_error:.4f}", tcp_distance=f"{s.tcp_distance:.4f}",
            platform_distance=f"{s.platform_distance:.4f}", primary_residual_1=f"{s.primary_residual_1:.3e}",
            primary_residual_2=f"{s.primary_residual_2:.3e}", speed_scale=f"{s.speed_scale:.3f}",
            rejected_goals=self._rejections,
            last_rejection=self._last_rejection, controller_tracking=tracking,
            measured_state="waiting" if not self._initialized else "stale" if self._stale else "fresh",
            callback_errors=self._callback_errors, last_callback_error=self._last_error,
            traction=f"{self.traction.traction:.3f}",
            malformed_state_messages=self.state.malformed,
            pending_platform_goal="none" if self._pending_base is None else " ".join(
                f"{x:.4f}" for x in self._pending_base),
            goal="none" if goal is None else " ".join(f"{x:.4f}" for x in goal.position),
            **report.values()))
        self._status_pub.publish(status)            # the planner's own topic, for whoever drives goals
        self._diagnostics_pub.publish(status)       # and the robot's health, for the aggregator


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, TaskArbitration))


if __name__ == "__main__":
    main()
