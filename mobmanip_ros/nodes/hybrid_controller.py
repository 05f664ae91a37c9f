"""``hybrid_controller``: reference + measured state -> wheel and joint torques on the CAN bus (§4.2).

The measured state comes straight from the drives' CAN feedback (the same
frames arm_joint_state and wheel_odometry publish from): each cycle runs on
python-can's notifier thread the moment the arm bus completes a sample, so
the torque goes out with the least delay and no executor in the loop; a
watchdog timer runs the cycle itself when feedback stops. The selected law
(hybrid | smc | pid, ``core.controllers``) computes the 10 torques, they are
clipped to the actuators' limits and sent as CAN Simple torque commands;
/effort_command carries what was sent.

Safety. The drives are enabled (torque mode, closed loop) only once the state
and a reference are fresh. The controller falls back to a safe command within
the same period when it cannot trust its inputs:

* reference missing or older than ``max_reference_age`` (state fresh): with
  ``safe_mode: hold``, hold the pose it had (gravity plus a PD to it, wheels
  damped to rest); with ``safe_mode: brake``, as below;
* state older than ``max_state_age``, or a non-finite torque: brake, i.e. every
  drive to IDLE (wheels unpowered, arm joints on their brakes);
* ``~/stop`` (std_srvs/Trigger): brake, latched until ``~/enable``.
It resumes by itself when fresh data returns (except after ``~/stop``), and
brakes every drive when the node shuts down. Faults go to /diagnostics.
"""
from __future__ import annotations

import threading
import time

import can
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.core.controller_settings import ControllerSettings, build_controller
from mobmanip_ros.core.controllers import (
    MODES,
    ActuatorReference,
    ActuatorState,
    saturate,
)
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics, PlatformDynamics
from mobmanip_ros.core.identified_model import load_identified_arm
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.robot_model import RobotModel
from mobmanip_ros.core.sliding_mode import minimum_boundary_layer
from mobmanip_ros.hardware.bus import open_bus
from mobmanip_ros.hardware.bus_load import check_bus_load
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.feedback import FeedbackTracker, JointSample
from mobmanip_ros.hardware.protocol import AxisState, CanSimpleCodec, MessageId
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.parameters import CAN_SPECS, ParameterSpec, config_path, declare

DEFAULT = ControllerSettings()
G = DEFAULT.sliding
SPECS = CAN_SPECS + [
    ParameterSpec("mode", "hybrid", f"control law, one of {MODES}"),
    ParameterSpec("identified_parameters", "", "identified-arm YAML for the feed-forward; empty: nominal model"),
    ParameterSpec("alpha", G.alpha, "Eq. 43 alpha", 1e-6, 1e4),
    ParameterSpec("beta", G.beta, "Eq. 43 beta", 1e-6, 1e4),
    ParameterSpec("gamma", G.gamma, "Eq. 43 gamma (> 1)", 1.000001, 10.0),
    ParameterSpec("rho", G.rho, "Eq. 43 rho (0 < rho < 1)", 1e-6, 0.999999),
    ParameterSpec("k0", G.k0, "switching gain K0 (rad/s^2)", 0.0, 1e4),
    ParameterSpec("kp", G.kp, "reaching gain k_p (1/s)", 0.0, 1e4),
    ParameterSpec("kd", G.kd, "damping k_D (1/s)", 0.0, 1e4),
    ParameterSpec("boundary_layer", G.boundary_layer, "sat(s/Phi) boundary layer Phi (rad/s)", 1e-6, 100.0),
    ParameterSpec("epsilon", G.epsilon, "error below which sig(e)^rho turns linear (rad)", 1e-9, 1.0),
    ParameterSpec("smc_inertia_posture", list(DEFAULT.smc_inertia_posture),
                  "arm posture whose inertia diagonal scales plain SMC (rad)", length=6),
    ParameterSpec("pid_kp", list(DEFAULT.pid.kp), "PID K_p (N m/rad)", 0.0, 1e5, length=10),
    ParameterSpec("pid_ki", list(DEFAULT.pid.ki), "PID K_i (N m/(rad s))", 0.0, 1e5, length=10),
    ParameterSpec("pid_kd", list(DEFAULT.pid.kd), "PID K_d (N m s/rad)", 0.0, 1e5, length=10),
    ParameterSpec("pid_integral_limit", list(DEFAULT.pid.integral_limit), "PID integral clamp (N m)", 0.0, 1e5,
                  length=10),
    ParameterSpec("max_state_age", 0.05, "state older than this (s) brakes the robot", 0.001, 10.0),
    ParameterSpec("max_reference_age", 0.05, "reference older than this (s) triggers the safe command", 0.001, 10.0),
    ParameterSpec("safe_mode", "hold", "on a stale reference: hold (PD to the last pose) or brake"),
    ParameterSpec("hold_kp", [0.0] * 4 + [800.0, 800.0, 500.0, 100.0, 100.0, 60.0], "hold stiffness (N m/rad)",
                  0.0, 1e5, length=10),
    ParameterSpec("hold_kd", [1.0] * 4 + [80.0, 80.0, 50.0, 10.0, 10.0, 6.0], "hold damping (N m s/rad)",
                  0.0, 1e5, length=10),
    ParameterSpec("diagnostics_rate", 5.0, "rate of /diagnostics (Hz)", 0.1, 100.0),
    ParameterSpec("watchdog_rate", 50.0, "rate of the check that runs the safe command when feedback stops (Hz)",
                  1.0, 2000.0),
]
BRAKE, HOLD, ACTIVE = "brake", "hold", "active"


class HybridControllerNode(Node):
    NODE_NAME = "hybrid_controller"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.params = declare(self, SPECS)
        if p["mode"] not in MODES:
            raise ValueError(f"hybrid_controller: mode must be one of {MODES}, got {p['mode']!r}")
        if p["safe_mode"] not in (HOLD, BRAKE):
            raise ValueError(f"hybrid_controller: safe_mode must be hold or brake, got {p['safe_mode']!r}")
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        layout = load_drive_layout(config_path(p["drives_config"], "drives.yaml"), robot.actuator_names)
        for warning in check_bus_load(layout, p["control_rate"]):
            self.get_logger().warning(warning)
        self.dt = 1.0 / p["control_rate"]
        pl = robot.platform
        self.arm = ArmDynamics(RobotModel.from_config(robot).arm)
        combined = CombinedDynamics(PlatformDynamics(robot, MecanumKinematics(pl.wheel_radius, pl.half_wheelbase,
                                                                              pl.half_track)), self.arm)
        self.controller = self._make_controller(robot, combined)
        self.limits = np.concatenate([np.full(4, robot.platform.wheel_effort_limit), robot.arm.effort_limit])
        self.names = robot.actuator_names
        self._reference: tuple[ActuatorReference, float] | None = None
        self._codec = CanSimpleCodec()
        self._drives = layout.drives
        wanted = (MessageId.GET_ENCODER_ESTIMATES, MessageId.HEARTBEAT)
        self._buses = {"wheels": open_bus(p["can_interface"], p["wheel_bus_channel"], layout.bitrate,
                                          message_ids=wanted),
                       "arm": open_bus(p["can_interface"], p["arm_bus_channel"], layout.bitrate, message_ids=wanted)}
        self._trackers = {b: FeedbackTracker(layout.on_bus(b), self._codec) for b in self._buses}
        self._samples: dict[str, JointSample | None] = {"wheels": None, "arm": None}
        self._lock = threading.RLock()
        self.mode = BRAKE
        self.reason = "waiting for state and reference"
        self._latched = False
        self._hold_position: np.ndarray | None = None
        self._saturated = 0
        self._cycle_times: list[float] = []
        self._effort_pub = self.create_publisher(JointState, "/effort_command", 10)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointTrajectory, "/whole_body/reference", self._on_reference, 10)
        self.create_service(Trigger, "~/stop", self._on_stop)
        self.create_service(Trigger, "~/enable", self._on_enable)
        self._last_cycle = time.monotonic()
        self.create_timer(1.0 / p["watchdog_rate"], self._watchdog)
        self.create_timer(1.0 / p["diagnostics_rate"], self._publish_diagnostics)
        self._notifiers = [can.Notifier(bus, [lambda msg, b=name: self._on_frame(b, msg)])
                           for name, bus in self._buses.items()]
        self.context.on_shutdown(self._stop_notifiers)

    def _make_controller(self, robot, combined: CombinedDynamics):
        p = self.params
        settings = ControllerSettings.from_parameters(p)
        gains = settings.sliding
        if p["mode"] != "pid" and gains.boundary_layer < minimum_boundary_layer(gains, self.dt):
            self.get_logger().warning(f"boundary_layer {gains.boundary_layer} is below "
                                      f"{minimum_boundary_layer(gains, self.dt):.3f} for {1 / self.dt:.0f} Hz: "
                                      "the sampled sliding mode will chatter")
        identified = (load_identified_arm(p["identified_parameters"], self.arm, robot.arm.joint_names)
                      if p["identified_parameters"] and p["mode"] == "hybrid" else None)
        if identified is not None:
            self.get_logger().info(f"feed-forward from identified parameters {p['identified_parameters']}")
        return build_controller(settings, combined, identified)

    # -- inputs ------------------------------------------------------------------------------------------------
    def _on_reference(self, msg: JointTrajectory) -> None:
        if len(msg.points) != 1:
            self.get_logger().warning(f"reference with {len(msg.points)} points ignored (need 1)",
                                      throttle_duration_sec=1.0)
            return
        point = msg.points[0]
        arrays = [conversions.ordered(msg.joint_names, values, self.names)
                  for values in (point.positions, point.velocities, point.accelerations)]
        if any(a is None or not np.all(np.isfinite(a)) for a in arrays):
            self.get_logger().warning("reference with missing joints or non-finite values ignored",
                                      throttle_duration_sec=1.0)
            return
        with self._lock:
            self._reference = (ActuatorReference(*arrays), time.monotonic())

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            self._latched = True
            self._enter(BRAKE, "stopped by ~/stop; call ~/enable to resume")
        response.success, response.message = True, self.reason
        return response

    def _on_enable(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self._latched = False
        response.success, response.message = True, "re-enabled: resumes on fresh state and reference"
        self.get_logger().info(response.message)
        return response

    # -- output ------------------------------------------------------------------------------------------------
    def _send(self, frames_by_bus: dict[str, list[tuple[int, bytes]]]) -> None:
        for bus, frames in frames_by_bus.items():
            for can_id, data in frames:
                try:
                    self._buses[bus].send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
                except can.CanError as exc:
                    self.get_logger().error(f"CAN send on {bus} failed: {exc}", throttle_duration_sec=1.0)

    def _axis_frames(self, state: AxisState) -> dict[str, list[tuple[int, bytes]]]:
        out: dict[str, list[tuple[int, bytes]]] = {"wheels": [], "arm": []}
        for d in self._drives:
            if state == AxisState.CLOSED_LOOP_CONTROL:
                out[d.bus].append(self._codec.encode_controller_mode(d.node_id))
            out[d.bus].append(self._codec.encode_axis_state(d.node_id, state))
        return out

    def _enter(self, mode: str, reason: str) -> None:
        if (mode, reason) != (self.mode, self.reason):
            if mode == ACTIVE:
                self.get_logger().info(f"{mode}: {reason}")
            else:
                self.get_logger().warning(f"{mode}: {reason}")
        if mode == BRAKE and self.mode != BRAKE:
            self._send(self._axis_frames(AxisState.IDLE))
        elif mode != BRAKE and self.mode == BRAKE:
            self._send(self._axis_frames(AxisState.CLOSED_LOOP_CONTROL))
            self.controller.reset()
        if mode == HOLD and self.mode != HOLD:
            actuators = self._measured(time.time())
            self._hold_position = None if actuators is None else actuators[0]
        self.mode, self.reason = mode, reason

    def _send_torques(self, torque: np.ndarray) -> None:
        frames: dict[str, list[tuple[int, bytes]]] = {"wheels": [], "arm": []}
        for d, tau in zip(self._drives, torque, strict=True):
            frames[d.bus].append(self._codec.encode_torque(d.node_id, d.motor_torque(float(tau))))
        self._send(frames)

    def _on_frame(self, bus: str, msg: can.Message) -> None:
        """Notifier thread: decode feedback; a complete arm sample runs the control cycle."""
        try:
            tracker = self._trackers[bus]
            if tracker.ingest(msg.arbitration_id, bytes(msg.data), msg.timestamp, is_extended=msg.is_extended_id,
                              is_remote=msg.is_remote_frame):
                self._samples[bus] = tracker.take_sample()
                if bus == "arm":
                    self._cycle()
        except Exception as exc:  # noqa: BLE001 - the notifier thread must survive; the watchdog brakes
            self.get_logger().error(f"control cycle failed: {exc!r}", throttle_duration_sec=1.0)

    def _measured(self, now: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(positions, velocities) of the 10 actuators if both buses' samples are fresh, else None."""
        wheels, arm = self._samples["wheels"], self._samples["arm"]
        if wheels is None or arm is None or now - min(wheels.stamp, arm.stamp) > self.params["max_state_age"]:
            return None
        return np.concatenate([wheels.position, arm.position]), np.concatenate([wheels.velocity, arm.velocity])

    def _stop_notifiers(self) -> None:
        for notifier in self._notifiers:
            notifier.stop()

    def _hold_torque(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        target = self._hold_position if self._hold_position is not None else position
        kp, kd = np.array(self.params["hold_kp"]), np.array(self.params["hold_kd"])
        torque = kp * (target - position) - kd * velocity
        torque[4:] += self.arm.gravity(position[4:])
        return torque

    def _watchdog(self) -> None:
        """No feedback-driven cycle for 1.5 control periods: run one, which finds the state stale and acts on it."""
        if time.monotonic() - self._last_cycle > 1.5 * self.dt:
            self._cycle()

    def _cycle(self) -> None:
        with self._lock:
            self._cycle_locked()

    def _cycle_locked(self) -> None:
        start = time.perf_counter()
        self._last_cycle = time.monotonic()
        actuators = self._measured(time.time())
        state_fresh = actuators is not None
        now = time.monotonic()
        reference_fresh = self._reference is not None and now - self._reference[1] <= self.params["max_reference_age"]
        torque = np.zeros(10)
        if self._latched:
            self._enter(BRAKE, "stopped by ~/stop; call ~/enable to resume")
        elif not state_fresh:
            self._enter(BRAKE, "measured state missing or stale")
        elif not reference_fresh and self.params["safe_mode"] == BRAKE:
            self._enter(BRAKE, "reference missing or stale")
        else:
            position, velocity = actuators
            if reference_fresh:
                try:
                    out = self.controller.compute(ActuatorState(position, velocity), self._reference[0], self.dt)
                    torque = out.torque
                    mode, reason = ACTIVE, f"tracking ({self.params['mode']})"
                except ValueError as exc:
                    torque, mode, reason = np.full(10, np.nan), BRAKE, f"controller refused its input: {exc}"
            else:
                torque, mode, reason = self._hold_torque(position, velocity), HOLD, "reference missing or stale"
            if not np.all(np.isfinite(torque)):
                self._enter(BRAKE, reason if mode == BRAKE else "non-finite torque")
                torque = np.zeros(10)
            else:
                self._enter(mode, reason)
                torque, clipped = saturate(torque, self.limits)
                self._saturated += clipped
                self._send_torques(torque)
        self._effort_pub.publish(conversions.joint_state(self.get_clock().now().to_msg(), self.names,
                                                         effort=torque))
        self._cycle_times.append(time.perf_counter() - start)

    def _publish_diagnostics(self) -> None:
        times = np.array(self._cycle_times[-500:]) * 1e3
        self._cycle_times = self._cycle_times[-500:]
        faults = [f for t in self._trackers.values() for f in t.drive_faults()]
        level = {ACTIVE: diagnostics.OK, HOLD: diagnostics.WARN, BRAKE: diagnostics.WARN}[self.mode]
        if faults:
            level = diagnostics.ERROR
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), diagnostics.status(
            "hybrid_controller", level, f"{self.mode}: {self.reason}", mode=self.mode, law=self.params["mode"],
            saturated=self._saturated, latched=self._latched, drive_faults=";".join(faults),
            cycle_ms_median=f"{np.median(times):.3f}" if times.size else "nan",
            cycle_ms_max=f"{times.max():.3f}" if times.size else "nan")))

    def destroy_node(self) -> None:
        """Brake every drive before going away."""
        self._stop_notifiers()
        self._send(self._axis_frames(AxisState.IDLE))
        for bus in self._buses.values():
            bus.shutdown()
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, HybridControllerNode))


if __name__ == "__main__":
    main()
