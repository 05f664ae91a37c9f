"""``task_arbitration``: goal poses -> the whole-body reference, by null-space task arbitration (§3).

Subscribes /goal_pose (geometry_msgs/PoseStamped, the TCP target in ``odom``),
the optional /base_goal_pose (platform x, y, yaw), the measured state, and
optionally an external localisation (``localization_topic``, nav_msgs/Odometry):
with it the planner closes its outer loop on that pose and estimates the
wheels' traction against the wheel odometry (``core/traction``), so slip is
compensated instead of drifting;
publishes at the control rate /whole_body/reference (one-point
JointTrajectory of all 10 actuators), /tcp_pose (the TCP from the measured
state), and /whole_body/status (DiagnosticArray: goal state, psi, mu,
distances, active priority, rejections). A new goal preempts the old one; a
reached goal is held; a bad goal is rejected with its reason and the robot
keeps doing what it did.
"""
from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.core.arbitration import GoalRejected, PlannerParameters, WholeBodyPlanner
from mobmanip_ros.core.criteria import SwitchingParameters
from mobmanip_ros.core.kinematics import WholeBodyKinematics
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.robot_model import RobotModel
from mobmanip_ros.core.traction import TractionEstimator
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.parameters import ParameterSpec, config_path, declare
from mobmanip_ros.ros.state_cache import StateCache

P = PlannerParameters()
S = SwitchingParameters()
SPECS = [
    ParameterSpec("robot_config", "", "robot description YAML; empty: the package's config/robot.yaml"),
    ParameterSpec("control_rate", 250.0, "reference rate (Hz)", 1.0, 2000.0),
    ParameterSpec("status_rate", 10.0, "rate of /whole_body/status (Hz)", 0.1, 100.0),
    ParameterSpec("odom_frame", "odom", "the only frame goals are accepted in"),
    ParameterSpec("max_goal_age", 5.0, "goals stamped longer ago than this (s) are rejected; 0 = no check",
                  0.0, 3600.0),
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
    ParameterSpec("posture", list(P.posture), "arm posture the redundancy is drawn to (rad)", length=6),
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


WHEEL_REBASE_FACTOR = 10.0
"""A wheel this many resync thresholds (rad) behind its reference gets its reference angle moved to it."""


class TaskArbitration(Node):
    NODE_NAME = "task_arbitration"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.params = declare(self, SPECS)
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        self.names = robot.actuator_names
        pl = robot.platform
        self.kinematics = WholeBodyKinematics(RobotModel.from_config(robot),
                                              MecanumKinematics(pl.wheel_radius, pl.half_wheelbase, pl.half_track))
        switching = SwitchingParameters(p["reach"], p["reach_hysteresis"], p["mu_max"], p["mu_hysteresis"],
                                        p["max_tcp_time"], p["psi_rate"])
        params = PlannerParameters(
            p["tcp_gain"], p["tcp_max_speed"], p["orientation_gain"], p["orientation_max_speed"], p["base_gain"],
            p["base_max_speed"], p["base_max_yaw_rate"], p["posture_gain"], tuple(p["posture"]),
            p["wheel_max_acceleration"], p["joint_max_acceleration"], p["velocity_scale"], p["position_tolerance"],
            p["orientation_tolerance"], p["base_standoff"], switching=switching)
        limits = np.concatenate([np.full(4, pl.wheel_velocity_limit), robot.arm.velocity_limit])
        self.planner = WholeBodyPlanner(self.kinematics, params, limits, robot.arm.position_limit)
        self.state = StateCache(self, pl.wheel_names, robot.arm.joint_names, with_odometry=True,
                                localization_topic=p["localization_topic"])
        self._localized = bool(p["localization_topic"])
        self.traction = TractionEstimator(pl.half_wheelbase + pl.half_track, p["traction_time_constant"])
        self._initialized = False
        self._pending_base: np.ndarray | None = None
        self._last_event = "waiting for state"
        self._rejections = 0
        self._dt = 1.0 / p["control_rate"]
        self._ref_pub = self.create_publisher(JointTrajectory, "/whole_body/reference", 10)
        self._tcp_pub = self.create_publisher(PoseStamped, "/tcp_pose", 10)
        self._status_pub = self.create_publisher(DiagnosticArray, "/whole_body/status", 10)
        self.create_subscription(PoseStamped, "/goal_pose", self._on_goal, 10)
        self.create_subscription(PoseStamped, "/base_goal_pose", self._on_base_goal, 10)
        self.create_timer(self._dt, self._step)
        self.create_timer(1.0 / p["status_rate"], self._publish_status)

    # -- goals ---------------------------------------------------------------------------------------------------
    def _check_header(self, msg: PoseStamped) -> None:
        if msg.header.frame_id != self.params["odom_frame"]:
            raise GoalRejected(f"frame {msg.header.frame_id!r} is not {self.params['odom_frame']!r} "
                               "(no tf here to transform it)")
        stamp = conversions.seconds_from_stamp(msg.header.stamp)
        age = self.get_clock().now().nanoseconds * 1e-9 - stamp
        if self.params["max_goal_age"] > 0 and stamp > 0 and age > self.params["max_goal_age"]:
            raise GoalRejected(f"goal stamped {age:.1f} s ago (max_goal_age {self.params['max_goal_age']} s)")

    def _reject(self, what: str, reason: str) -> None:
        self._rejections += 1
        self._last_event = f"{what} rejected: {reason}"
        self.get_logger().warning(self._last_event)

    def _on_goal(self, msg: PoseStamped) -> None:
        try:
            self._check_header(msg)
            target = conversions.se3_from_pose(msg.pose)
            if not self._initialized:
                raise GoalRejected("no measured state yet")
            goal = self.planner.set_goal(target.translation, target.rotation, self._pending_base)
        except (GoalRejected, ValueError) as exc:
            self._reject("goal", str(exc))
            return
        self._pending_base = None
        self._last_event = (f"goal accepted: TCP {np.round(goal.position, 3).tolist()}, platform "
                            f"{np.round(goal.base_pose, 3).tolist()}{' (given)' if goal.base_given else ''}")
        self.get_logger().info(self._last_event)

    def _on_base_goal(self, msg: PoseStamped) -> None:
        try:
            self._check_header(msg)
            pose = conversions.se3_from_pose(msg.pose)
            base = np.array([pose.translation[0], pose.translation[1], pin.rpy.matrixToRpy(pose.rotation)[2]])
            if not np.all(np.isfinite(base)):
                raise GoalRejected("platform goal contains NaN or inf")
            goal = self.planner.goal
            if goal is not None and self.planner.status.state != "reached":
                self.planner.set_goal(goal.position, goal.rotation, base)
                self._last_event = f"platform goal {np.round(base, 3).tolist()} applied to the current goal"
            else:
                self._pending_base = base
                self._last_event = f"platform goal {np.round(base, 3).tolist()} kept for the next TCP goal"
        except (GoalRejected, ValueError) as exc:
            self._reject("platform goal", str(exc))
            return
        self.get_logger().info(self._last_event)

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

    def _step(self) -> None:
        measured = self._measured()
        if measured is None:
            if self._initialized:
                self._last_event = "measured state stale: reference paused"
            return
        position, base = measured
        threshold = self.params["resync_threshold"]
        gap = max(np.max(np.abs(position[4:] - self.planner.position[4:])),
                  float(np.linalg.norm(base[:2] - self.planner.base_pose[:2])))
        if not self._initialized or gap > threshold:
            if self._initialized:
                self.get_logger().warning(f"reference {gap:.3f} from the measured arm or platform: restarted from it",
                                          throttle_duration_sec=1.0)
            self.planner.reset(position[:4], position[4:], base)
            self._initialized = True
        elif np.max(np.abs(position[:4] - self.planner.position[:4])) > WHEEL_REBASE_FACTOR * threshold:
            self.planner.rebase_wheels(position[:4])
        traction = (self.traction.update(self.state.localization.value[1], self.state.odom_twist, self._dt)
                    if self._localized else 1.0)
        self.planner.step(self._dt, measured=(base, position[4:]), traction=traction)
        stamp = self.get_clock().now().to_msg()
        self._ref_pub.publish(conversions.trajectory_point_reference(
            stamp, self.names, self.planner.position, self.planner.velocity, self.planner.acceleration))
        self._tcp_pub.publish(conversions.pose_stamped(self.params["odom_frame"], stamp,
                                                       self.kinematics.tcp_pose(base, position[4:])))

    def _publish_status(self) -> None:
        s = self.planner.status
        level = diagnostics.OK if self._initialized else diagnostics.STALE
        if self._last_event.startswith(("goal rejected", "platform goal rejected", "measured state stale")):
            level = diagnostics.WARN
        goal = self.planner.goal
        self._status_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), diagnostics.status(
            "task_arbitration", level, self._last_event, state=s.state, psi=f"{s.psi:.3f}", priority=s.priority,
            mu=f"{s.mu:.2f}", tcp_error=f"{s.tcp_error:.5f}", orientation_error=f"{s.orientation_error:.4f}",
            base_error=f"{s.base_error:.4f}", tcp_distance=f"{s.tcp_distance:.4f}",
            platform_distance=f"{s.platform_distance:.4f}", primary_residual_1=f"{s.primary_residual_1:.3e}",
            primary_residual_2=f"{s.primary_residual_2:.3e}", rejected_goals=self._rejections,
            traction=f"{self.traction.traction:.3f}",
            malformed_state_messages=self.state.malformed,
            goal="none" if goal is None else " ".join(f"{x:.4f}" for x in goal.position))))


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, TaskArbitration))


if __name__ == "__main__":
    main()
