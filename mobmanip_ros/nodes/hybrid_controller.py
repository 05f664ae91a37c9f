"""``hybrid_controller``: reference + measured state -> wheel and joint torques on the CAN bus (§4.2).

The ROS surface of the controller: parameters, lifecycle, topics, services and diagnostics. What the motors get
is decided by ``control.loop.ControlLoop``: the supervisor (``control.supervisor``, docs/safety.md has the modes)
over the stack ``control.stack`` builds and the drives ``hardware.drive_set.DriveSet`` speaks to, cycling on the
CAN receive thread. With ``control_process`` (the default) that loop runs in a child process that imports no ROS
(``control.isolated``): the middleware can hold this process up for a third of a second when a participant joins
the graph, and the motors must not wait for it. If this process dies, the child stops the motors itself; if the
child dies, the drives' watchdog and platform_guard stop them, and this node reports the fault. On the
in-process ``virtual`` bus (tests, the one-process sim) the loop runs on this node's threads.
/effort_command carries what was sent (stamped with its cycle's instant, mapped onto the node's ROS clock),
/hybrid_controller/tracking (std_msgs/Bool, latched) whether the law tracks the reference. The loop's clock is
the wall clock, the one socketcan stamps frames with; a reference's stamp (the node's ROS clock) is mapped
onto it when it arrives. While this node's process is stopped (a debugger, the middleware) the loop holds on
the stale reference; the ROS ~/estop cannot be reached then, which is one reason the robot's hardware Estop
chain must not depend on this software (docs/safety.md).

A managed node (``ros.managed``): configure opens the buses and follows the feedback, drives idle; activate
clears the drives' errors and arms on trusted inputs; deactivate brakes and returns once every drive is IDLE;
cleanup closes the buses. ``~/estop`` sends ODrive's Estop to every drive and deactivates; ``~/clear_estop``
(while inactive) is its explicit reset. A fault deactivates the node; activate is the way back.
"""
from __future__ import annotations

import threading
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.control.isolated import IsolatedProcessError
from mobmanip_ros.control.loop import ControlLoop, ControlReport, DriveReport, IsolatedControlLoop
from mobmanip_ros.control.supervisor import ACTIVE, ARMED_MODES, BRAKE, FAULT, HOLD, TimedReference
from mobmanip_ros.core.controller_settings import LAW
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.controller_parameters import RENAMED, SPECS
from mobmanip_ros.ros.managed import ManagedNode
from mobmanip_ros.ros.parameters import config_path, declare, on_tunable_change
from mobmanip_ros.ros.rclpy_internals import parameter_overrides

__all__ = ["SPECS", "HybridControllerNode", "main"]
REFERENCE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
"""Only the newest reference: one that waited behind others in a queue is old by the time it is read."""
LEVELS = {ACTIVE: diagnostics.OK, HOLD: diagnostics.WARN, BRAKE: diagnostics.WARN, FAULT: diagnostics.ERROR}
DRIVE_LEVELS = {"ok": diagnostics.OK, "warn": diagnostics.WARN, "error": diagnostics.ERROR,
                "stale": diagnostics.STALE}
CROSS_PROCESS_INTERFACES = ("socketcan", "unix")
"""Buses a child process can open as well; python-can's ``virtual`` bus exists only inside one process."""


class HybridControllerNode(ManagedNode):
    NODE_NAME = "hybrid_controller"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        old = sorted(set(RENAMED) & set(parameter_overrides(self)))
        if old:
            raise ConfigError("hybrid_controller: parameter(s) renamed: " + ", ".join(f"{n} is now {RENAMED[n]}"
                                                                                      for n in old))
        p = self.params = declare(self, SPECS)
        loop_params = {**p, "robot_config": config_path(p["robot_config"], "robot.yaml"),
                       "drives_config": config_path(p["drives_config"], "drives.yaml")}
        self.names = load_robot_config(loop_params["robot_config"]).actuator_names
        self._configured = False
        self._streaming = False
        self._tracking_lock = threading.Lock()
        self.isolated = p["control_process"] and p["can_interface"] in CROSS_PROCESS_INTERFACES
        if self.isolated:
            self.loop: ControlLoop | IsolatedControlLoop = IsolatedControlLoop(loop_params, self._on_event,
                                                                                self._on_loop_exit)
        else:
            self.loop = ControlLoop(loop_params, self._on_event)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._effort_commands = conversions.JointStateStream(self.names)
        self._effort_pub = self.create_publisher(JointState, topics.EFFORT_COMMAND, 10)
        self._tracking_pub = self.create_publisher(Bool, topics.TRACKING, latched)
        self._diagnostics_pub = diagnostics.publisher(self)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self._on_reference, REFERENCE_QOS)
        self.create_service(Trigger, "~/estop", self._on_estop)
        self.create_service(Trigger, "~/clear_estop", self._on_clear_estop)
        self.create_timer(1.0 / p["watchdog_rate"], self._watch)
        self.create_timer(1.0 / p["diagnostics_rate"], self._publish_diagnostics)
        self._publish_tracking()
        on_tunable_change(self, SPECS, self.params, self._retune, foreign_allowed=lambda: not self.is_active)

    @property
    def mode(self) -> str:
        return self.loop.mode

    @property
    def reason(self) -> str:
        return self.loop.reason

    def _on_event(self, kind: str, *args) -> None:
        """The loop's events (its receive thread, or the isolated process's reader thread)."""
        if kind == "log":
            self._log(*args)
        elif kind == "mode":
            self._publish_tracking()
        elif kind == "torques" and self._streaming:
            to_ros = self._ros_now() - time.time()
            for stamp, torque in args[0]:
                self._effort_pub.publish(self._effort_commands.message(
                    conversions.stamp_from_seconds(stamp + to_ros), effort=torque))

    def _log(self, level: str, message: str) -> None:
        """The loop's log lines (one call site per severity: rclpy refuses a site that changes it)."""
        logger = self.get_logger()
        if level == "info":
            logger.info(message)
        elif level == "warning":
            logger.warning(message)
        else:
            logger.error(message)

    def _on_loop_exit(self, description: str) -> None:
        """The isolated control process ended unasked: nothing commands the drives now (their watchdog idles
        them, platform_guard stops the platform). Reported as a fault; restarting the node is the way back."""
        loop = getattr(self, "loop", None)
        if not isinstance(loop, IsolatedControlLoop):         # it died while being built: start-up's error
            return
        loop.gone(f"{description}: restart hybrid_controller")
        self.get_logger().error(loop.reason)
        self._publish_tracking()

    # -- lifecycle ---------------------------------------------------------------------------------------------
    def configure(self) -> None:
        self.loop.configure()
        self._configured = True

    def activate(self) -> None:
        was = self.loop.activate()
        self.get_logger().info(f"drives' errors cleared; arming after {self.params['rearm_periods']} periods of "
                               "fresh state and reference" + (f" (was: {was})" if was else ""))

    def deactivate(self) -> None:
        self.loop.deactivate()

    def cleanup(self) -> None:
        self.loop.cleanup()
        self._configured = False

    def release(self) -> None:
        """The control process ends (it stops what is still armed) before this node's publishers go."""
        if self.isolated:
            self.loop.close()

    def _retune(self, changes: dict) -> None:
        """New gains from ``ros2 param set``, checked as a whole by the loop (``ValueError`` refuses)."""
        try:
            self.loop.retune(changes)
        except IsolatedProcessError as exc:
            raise ValueError(f"the control process did not take it: {exc}") from exc

    # -- inputs ------------------------------------------------------------------------------------------------
    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            reference, stamp, lead = conversions.checked_reference(msg, self.names, self._ros_now(),
                                                                   self.params["max_reference_age"])
        except (ValueError, TypeError) as exc:
            self.get_logger().warning(f"reference ignored: {exc}", throttle_duration_sec=1.0)
            return
        now = time.time()
        on_wall = stamp + now - self._ros_now()        # the stamp on the loop's clock
        try:
            self.loop.set_reference(TimedReference(ActuatorReference(*reference), on_wall, now, on_wall + lead))
        except IsolatedProcessError as exc:
            self.get_logger().error(f"reference not delivered: {exc}", throttle_duration_sec=1.0)

    def _ros_now(self) -> float:
        """s on the node's clock, the one the planner stamps its references with (ROS time under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_estop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Emergency stop: Estop to every drive before the reply, brake latched and the node deactivated."""
        if not self._configured:
            response.success, response.message = False, f"{self.lifecycle_state}: no bus open, nothing to stop"
            return response
        try:
            failed = self.loop.estop()
            response.success, response.message = not failed, "; ".join(failed) or f"{self.mode}: {self.reason}"
        except IsolatedProcessError as exc:
            response.success, response.message = False, f"the control process did not answer: {exc}"
        self.get_logger().error(f"emergency stop: {response.message}")
        if self.is_active:
            self.trigger_deactivate()
        return response

    def _on_clear_estop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """The explicit reset of an emergency stop, while inactive; the drives stay idle until activate."""
        if self.is_active or not self._configured:
            response.success = False
            response.message = f"{self.lifecycle_state}: clear an emergency stop while inactive (deactivate first)"
            return response
        try:
            failed = self.loop.clear_estop()
        except IsolatedProcessError as exc:
            failed = f"the control process did not answer: {exc}"
        response.success = not failed
        response.message = failed or "emergency stop cleared; the drives stay idle until activate"
        self.get_logger().warning(response.message)
        return response

    # -- supervision of the loop -------------------------------------------------------------------------------
    def _watch(self) -> None:
        """A latched fault deactivates the node (activate is the way back, as after an Estop); the loop streams
        its torques only while /effort_command has a subscriber (a publish nobody takes costs ~0.05 ms)."""
        if self.mode == FAULT and self.is_active:
            self.get_logger().error(f"deactivating on a fault: {self.reason}")
            self.trigger_deactivate()
        wanted = self._effort_pub.get_subscription_count() > 0
        if wanted != self._streaming:
            self._streaming = wanted
            try:
                self.loop.stream_torques(wanted)
            except IsolatedProcessError:
                pass                                  # reported by _on_loop_exit

    # -- output ------------------------------------------------------------------------------------------------
    def _publish_tracking(self) -> None:
        """The mode read and published under one lock: an older mode cannot overwrite a newer one."""
        with self._tracking_lock:
            self._tracking_pub.publish(Bool(data=self.mode == ACTIVE))

    def _publish_diagnostics(self) -> None:
        try:
            statuses = self._statuses(self.loop.report())
        except IsolatedProcessError as exc:
            statuses = [diagnostics.status(diagnostics.task_name(self, "control loop"), diagnostics.ERROR,
                                           f"{self.mode}: {self.reason} ({exc})", lifecycle=self.lifecycle_state,
                                           mode=self.mode, law=self.params[LAW], latched=self.reason)]
        self._publish_tracking()
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), *statuses))

    def _statuses(self, report: ControlReport) -> list:
        level, message = LEVELS[report.mode], f"{report.mode}: {report.reason}"
        if report.loop.missing and report.mode in ARMED_MODES:
            level, message = max(level, diagnostics.WARN), f"{message}; {report.loop.summary()}"
        own = diagnostics.status(diagnostics.task_name(self, "control loop"), level, message,
                                 lifecycle=self.lifecycle_state,
                                 mode=report.mode, law=self.params[LAW], latched=report.latch,
                                 control_process=self.loop.process.pid if self.isolated else "",
                                 **report.values, **report.loop.values())
        return [own, *(self._drive_status(d) for d in report.drives)]

    def _drive_status(self, d: DriveReport):
        return diagnostics.status(diagnostics.task_name(self, f"drive {d.joint}"), DRIVE_LEVELS[d.level], d.message,
                                  hardware_id=d.hardware_id, axis_state=d.axis_state,
                                  axis_error=f"0x{d.axis_error:x}", armed=d.armed)


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, HybridControllerNode))


if __name__ == "__main__":
    main()
