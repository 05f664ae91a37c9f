"""``hybrid_controller``: reference + measured state -> wheel and joint torques on the CAN bus (§4.2).

The ROS surface of the controller: parameters, lifecycle, topics, services and diagnostics. What the motors get
is decided by ``control.supervisor.Supervisor`` over the stack ``control.stack`` builds and the drives
``hardware.drive_set.DriveSet`` speaks to (docs/safety.md has the modes). Each cycle runs on the CAN receive
thread once a wake-up's frames are taken and an arm sample completed (the newest one only), so the torque goes
out with the least delay and no executor in the loop; a watchdog timer runs the cycle when feedback stops.
/effort_command carries what was sent, /hybrid_controller/tracking (std_msgs/Bool, latched) whether the law
tracks the reference. The supervisor's clock is the wall clock, the one socketcan stamps frames with; a
reference's stamp (the node's ROS clock) is mapped onto it when it arrives.

A managed node (``ros.managed``): configure opens the buses and follows the feedback, drives idle; activate
clears the drives' errors and arms on trusted inputs; deactivate brakes and returns once every drive is IDLE;
cleanup closes the buses. ``~/estop`` sends ODrive's Estop to every drive and deactivates; ``~/clear_estop``
(while inactive) is its explicit reset. A fault deactivates the node; activate is the way back.
"""
from __future__ import annotations

import threading
import time

import can
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.control.loop_health import LoopMonitor
from mobmanip_ros.control.stack import sampling_problem, stack_from_parameters
from mobmanip_ros.control.supervisor import (
    ACTIVE,
    ARMED_MODES,
    BRAKE,
    FAULT,
    HOLD,
    Supervisor,
    SupervisorSettings,
    TimedReference,
)
from mobmanip_ros.core.controller_settings import LAW, ControllerSettings
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.bus import BusListener, listen, open_buses, send_frames
from mobmanip_ros.hardware.bus_load import check_bus_load
from mobmanip_ros.hardware.drive_set import DriveSet
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.protocol import AxisState, MessageId
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.controller_parameters import RENAMED, SPECS
from mobmanip_ros.ros.managed import ManagedNode
from mobmanip_ros.ros.parameters import config_path, declare, on_tunable_change

__all__ = ["SPECS", "HybridControllerNode", "main"]
REFERENCE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
"""Only the newest reference: one that waited behind others in a queue is old by the time it is read."""
SHUTDOWN_STOP_LIMIT = 3.0
"""s the shutdown waits at most for the wheels' ramp (30 rad/s at the slowest deceleration allowed takes longer)."""
LEVELS = {ACTIVE: diagnostics.OK, HOLD: diagnostics.WARN, BRAKE: diagnostics.WARN, FAULT: diagnostics.ERROR}


class HybridControllerNode(ManagedNode):
    NODE_NAME = "hybrid_controller"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        old = sorted(set(RENAMED) & set(self._parameter_overrides))
        if old:
            raise ConfigError("hybrid_controller: parameter(s) renamed: " + ", ".join(f"{n} is now {RENAMED[n]}"
                                                                                      for n in old))
        p = self.params = declare(self, SPECS)
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        layout = load_drive_layout(config_path(p["drives_config"], "drives.yaml"), robot.actuator_names)
        for warning in check_bus_load(layout, p["control_rate"]):
            self.get_logger().warning(warning)
        detection = p["max_state_age"] + 1.0 / p["watchdog_rate"]
        if detection >= layout.command_timeout:
            raise ConfigError(f"hybrid_controller: max_state_age + 1/watchdog_rate = {detection:.3f} s must be below "
                              f"the drives' command_timeout ({layout.command_timeout} s, drives.yaml): the drives "
                              "would time out and coast before the controller noticed stale feedback")
        try:
            settings = SupervisorSettings.from_parameters(p)
            self.stack = stack_from_parameters(robot, p)
        except ValueError as exc:
            raise ConfigError(f"hybrid_controller: {exc}") from exc
        if problem := sampling_problem(ControllerSettings.from_parameters(p), self.stack.dt):
            self.get_logger().warning(f"{problem}: the sampled sliding mode will chatter")
        self.names, self.dt = robot.actuator_names, self.stack.dt
        self._channels = {"wheels": p["wheel_bus_channel"], "arm": p["arm_bus_channel"]}
        self._bitrate = layout.bitrate
        self._buses: dict[str, can.BusABC] = {}
        self._listener: BusListener | None = None
        self.drives = DriveSet(layout, robot, self._channels, lambda bus, frames: send_frames(self._buses[bus], frames),
                               feedback_period=self.dt)
        self.supervisor = Supervisor(self.stack, self.drives, settings, self._log, self._publish_tracking)
        self._lock = threading.RLock()
        self._new_sample = False
        self.callback_errors = 0                 # exceptions caught in the receive callback (a bug if not 0)
        self._cycle_times: list[float] = []
        self._loop = LoopMonitor(p["control_rate"])
        self._last_cycle = time.monotonic()
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._effort_pub = self.create_publisher(JointState, topics.EFFORT_COMMAND, 10)
        self._tracking_pub = self.create_publisher(Bool, topics.TRACKING, latched)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self._on_reference, REFERENCE_QOS)
        self.create_service(Trigger, "~/estop", self._on_estop)
        self.create_service(Trigger, "~/clear_estop", self._on_clear_estop)
        self.create_timer(1.0 / p["watchdog_rate"], self._watchdog)
        self.create_timer(1.0 / p["diagnostics_rate"], self._publish_diagnostics)
        self._publish_tracking()
        on_tunable_change(self, SPECS, self.params, self._retune, foreign_allowed=lambda: not self.is_active)
        self.context.on_shutdown(self._stop_listening)

    @property
    def mode(self) -> str:
        return self.supervisor.mode

    @property
    def reason(self) -> str:
        return self.supervisor.reason

    def _log(self, level: str, message: str) -> None:
        """The supervisor's log lines (one call site per severity: rclpy refuses a site that changes it)."""
        logger = self.get_logger()
        if level == "info":
            logger.info(message)
        elif level == "warning":
            logger.warning(message)
        else:
            logger.error(message)

    # -- lifecycle ---------------------------------------------------------------------------------------------
    def configure(self) -> None:
        wanted = (MessageId.GET_ENCODER_ESTIMATES, MessageId.HEARTBEAT, MessageId.SET_CONTROLLER_MODE)
        self._buses = open_buses(self.params["can_interface"], self._channels, self._bitrate, message_ids=wanted)
        self._listener = listen(self._buses, self._on_frame, self._receive_failed, self._on_batch)

    def activate(self) -> None:
        with self._lock:
            was = self.supervisor.activate(time.time())
        self.get_logger().info(f"drives' errors cleared; arming after {self.params['rearm_periods']} periods of "
                               "fresh state and reference" + (f" (was: {was})" if was else ""))

    def deactivate(self) -> None:
        """Brake now and return once every drive is IDLE (the stop runs on feedback-driven cycles, or on cycles run
        here when the feedback stops); what is still armed after SHUTDOWN_STOP_LIMIT goes IDLE then."""
        if not self._buses:
            return
        with self._lock:
            self.supervisor.deactivate(time.time())
        deadline = time.monotonic() + SHUTDOWN_STOP_LIMIT
        while self.supervisor.stopping and time.monotonic() < deadline:
            time.sleep(self.dt)
            if time.monotonic() - self._last_cycle > 1.5 * self.dt:
                self._cycle()
        with self._lock:
            self.supervisor.disarm_all()

    def cleanup(self) -> None:
        """Stop before the buses close: the arm on its brakes, the wheels ramped to rest by their own loop, IDLE."""
        self._stop_listening()
        with self._lock:
            start = time.monotonic()
            self.supervisor.begin_shutdown_stop(time.time())
            while self.supervisor.stopping and time.monotonic() - start < SHUTDOWN_STOP_LIMIT:
                time.sleep(self.dt)
                self.supervisor.continue_shutdown_stop(time.time())
            self.supervisor.disarm_all(every=True)
            for bus in self._buses.values():
                bus.shutdown()
            self._buses = {}

    def _stop_listening(self) -> None:
        if self._listener is not None:
            self._listener.stop()
            self._listener = None

    def _retune(self, changes: dict) -> None:
        """New gains from ``ros2 param set``, checked as a whole (``ValueError`` refuses), applied between two
        cycles and in place: the law keeps its state, a PID its integral's torque."""
        p = {**self.params, **changes}
        with self._lock:
            self.stack.retune(ControllerSettings.from_parameters(p), np.array(p["hold.kp"]), np.array(p["hold.kd"]),
                              armed=self.mode in ARMED_MODES)

    # -- inputs ------------------------------------------------------------------------------------------------
    def _on_frame(self, bus: str, msg: can.Message) -> None:
        """Receive thread: decode feedback (the cycle runs once the wake-up's frames are all taken)."""
        with self._lock:
            completed = self.drives.ingest(bus, msg.arbitration_id, bytes(msg.data), msg.timestamp,
                                           is_extended=msg.is_extended_id, is_remote=msg.is_remote_frame,
                                           is_error_frame=msg.is_error_frame)
            self._new_sample |= completed and bus == "arm"

    def _on_batch(self) -> None:
        """Receive thread, after a wake-up's frames: one cycle on the newest arm sample, if a new one came."""
        try:
            if self._new_sample:
                self._cycle()
        except Exception as exc:  # noqa: BLE001 - the receive thread must survive; the watchdog brakes
            self.callback_errors += 1
            self.get_logger().error(f"control cycle failed: {exc!r}", throttle_duration_sec=1.0)

    def _receive_failed(self, exc: Exception) -> None:
        self.get_logger().error(f"CAN receive failed: {exc!r}", throttle_duration_sec=1.0)

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            reference, stamp, lead = conversions.checked_reference(msg, self.names, self._ros_now(),
                                                                   self.params["max_reference_age"])
        except (ValueError, TypeError) as exc:
            self.get_logger().warning(f"reference ignored: {exc}", throttle_duration_sec=1.0)
            return
        now = time.time()
        on_wall = stamp + now - self._ros_now()        # the stamp on the supervisor's clock
        with self._lock:
            self.supervisor.set_reference(TimedReference(ActuatorReference(*reference), on_wall, now, on_wall + lead))

    def _ros_now(self) -> float:
        """s on the node's clock, the one the planner stamps its references with (ROS time under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_estop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Emergency stop: Estop to every drive before the reply, brake latched and the node deactivated."""
        if not self._buses:
            response.success, response.message = False, f"{self.lifecycle_state}: no bus open, nothing to stop"
            return response
        with self._lock:
            failed = self.supervisor.estop(time.time())
            response.success, response.message = not failed, "; ".join(failed) or f"{self.mode}: {self.reason}"
        self.get_logger().error(f"emergency stop: {response.message}")
        if self.is_active:
            self.trigger_deactivate()
        return response

    def _on_clear_estop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """The explicit reset of an emergency stop, while inactive; the drives stay idle until activate."""
        if self.is_active or not self._buses:
            response.success = False
            response.message = f"{self.lifecycle_state}: clear an emergency stop while inactive (deactivate first)"
            return response
        with self._lock:
            failed = self.supervisor.clear_estop(time.time())
        response.success = not failed
        response.message = failed or "emergency stop cleared; the drives stay idle until activate"
        self.get_logger().warning(response.message)
        return response

    # -- the cycle ---------------------------------------------------------------------------------------------
    def _watchdog(self) -> None:
        """No feedback-driven cycle for 1.5 control periods: run one, which finds the state stale and acts on it.
        A latched fault deactivates the node: activate is the way back, as after an Estop."""
        if not self._buses:
            return
        if time.monotonic() - self._last_cycle > 1.5 * self.dt:
            self._cycle()
        if self.mode == FAULT and self.is_active:
            self.get_logger().error(f"deactivating on a fault: {self.reason}")
            self.trigger_deactivate()

    def _cycle(self) -> None:
        with self._lock:
            start, self._last_cycle, self._new_sample = time.perf_counter(), time.monotonic(), False
            self._loop.tick(self._last_cycle)
            torque = self.supervisor.cycle(time.time())
            if self._effort_pub.get_subscription_count():    # (a publish nobody takes costs ~0.05 ms here)
                self._effort_pub.publish(conversions.joint_state(self.get_clock().now().to_msg(), self.names,
                                                                 effort=torque))
            self._cycle_times.append(time.perf_counter() - start)

    # -- output ------------------------------------------------------------------------------------------------
    def _publish_tracking(self) -> None:
        self._tracking_pub.publish(Bool(data=self.mode == ACTIVE))

    def _publish_diagnostics(self) -> None:
        with self._lock:
            times, self._cycle_times = np.array(self._cycle_times[-500:]) * 1e3, []
            loop, c, s = self._loop.report(), self.supervisor.counters, self.supervisor
            level, message = LEVELS[self.mode], f"{self.mode}: {self.reason}"
            if loop.missing and self.mode in ARMED_MODES:
                level, message = max(level, diagnostics.WARN), f"{message}; {loop.summary()}"
            statuses = [diagnostics.status(
                f"{self.get_name()}: control loop", level, message, lifecycle=self.lifecycle_state, mode=self.mode,
                law=self.params[LAW], saturated=c.saturated, latched=s.latch or "",
                callback_errors=self.callback_errors,
                drive_faults=";".join(s.faults.values()), reference_limited_periods=c.limited_periods,
                reference_largest_excess=f"{c.largest_excess:.4f}", late_samples=s.timing.late_samples,
                dropped_samples=s.timing.dropped_samples,
                send_errors=" ".join(f"{k}={v}" for k, v in sorted(self.drives.send_errors.items())),
                cycle_ms_median=f"{np.median(times):.3f}" if times.size else "nan",
                cycle_ms_max=f"{times.max():.3f}" if times.size else "nan", **loop.values())]
            c.largest_excess = 0.0
            statuses += [self._drive_status(*status) for status in self.drives.drive_status()]
            self._publish_tracking()        # under the lock: a mode change cannot be overwritten by an old one
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), *statuses))

    def _drive_status(self, drive, state: int, error: int, heartbeat: float):
        """A drive's status: ERROR with its fault, STALE when its heartbeat is older than the arming grace (or never
        came), WARN when idle while its bus is armed, else OK."""
        armed, age = self.drives.armed[drive.bus], time.time() - heartbeat
        if fault := self.supervisor.faults.get(drive.joint):
            level, message = diagnostics.ERROR, fault
        elif not age <= self.drives.arming_grace:
            level, message = diagnostics.STALE, "no heartbeat" + (f" for {age:.2f} s" if age == age else " yet")
        elif armed and state != AxisState.CLOSED_LOOP_CONTROL:
            level, message = diagnostics.WARN, f"axis state {state} while armed (arming)"
        else:
            level, message = diagnostics.OK, "ok"
        return diagnostics.status(f"{self.get_name()}: drive {drive.joint}", level, message,
                                  hardware_id=f"{self._channels[drive.bus]}:{drive.node_id}", axis_state=state,
                                  axis_error=f"0x{error:x}", armed=armed)


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, HybridControllerNode))


if __name__ == "__main__":
    main()
