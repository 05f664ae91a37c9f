"""``hybrid_controller``: reference + measured state -> wheel and joint torques on the CAN bus (§4.2).

The measured state comes straight from the drives' CAN feedback (the same
frames arm_joint_state and wheel_odometry publish from): each cycle runs on
the receive thread (hardware.bus.listen) the moment the arm bus completes a sample, so
the torque goes out with the least delay and no executor in the loop; a
watchdog timer runs the cycle itself when feedback stops. The selected law
(hybrid | smc | pid, ``core.controllers``) computes the 10 torques, they are
clipped to the actuators' limits and sent as CAN Simple torque commands;
/effort_command carries what was sent.

Modes, and what the motors get in each (every change starts from the measured state):

* ``active``: the law tracks the reference, brought from the instant it is for (its stamp plus its point's
  time_from_start, refused beyond ``max_reference_age``) to each bus's sample instant at its own velocity
  and acceleration (a planner step that comes a period late is no error jump), then passed through
  ``core.reference_limiter`` (a step or a
  rate beyond the actuators' velocity and the configured acceleration limits is slewed, and the excess
  reported), started at the measured state on every arming.
* ``hold`` (state fresh, reference missing or stamped longer than ``max_reference_age`` ago, ``safe_mode: hold``;
  the subscription keeps only the newest reference and ages it by its header stamp, so a backlog
  delivered after a stall is stale, not fresh):
  gravity plus a PD to a constant-deceleration stop from the state at entry (``core.stopping``), plus the
  torque the law's integral held at entry (frozen), so the arm and the wheels come to rest where their
  motion naturally ends, with no step in the command.
* ``brake`` (state stale, the node not active, a refused input, or ``safe_mode: brake``): the arm drives go to
  IDLE at once (their brakes hold), the wheel drives switch to velocity control and are ramped to
  zero speed at ``wheel_stop_deceleration`` by their own velocity loop (which needs no host feedback),
  then go IDLE: the platform stops instead of coasting.
* ``fault`` (a drive reports an axis error or leaves closed loop while armed, or CAN sends fail for
  ``max_failed_send_periods``): as brake, latched, with the reason per drive in /diagnostics.

Leaving brake re-arms only after ``rearm_periods`` consecutive periods of trusted inputs (a flickering
feedback cannot toggle the drives), with at most one axis-state request per drive and period.

A managed node (``ros.managed``; ros2_control's controllers and ros_odrive work the same way): configure
opens the buses and follows the feedback, drives idle; only activate arms them (it sends Clear_Errors to
every drive first, then re-arms as above); deactivate brakes and returns once every drive is IDLE; cleanup
closes the
buses. Brake is latched in every state but active, so a controller restarted after a crash (it starts
inactive) leaves the drives idle until someone activates it. ``~/estop`` sends ODrive's Estop frame to
every drive (each disarms at once, its error latched in the drive until Clear_Errors) and deactivates the
node; activate is then refused until ``~/clear_estop`` (while inactive) resets it, also when the only
record is a drive's heartbeat (a restarted controller). A fault deactivates the node too (from the
executor, within one watchdog period of the brake, which is immediate), the reason kept in /diagnostics;
activate is the way back. /hybrid_controller/tracking
(std_msgs/Bool, latched) says whether the law tracks the reference, so the planner holds its reference
at the measured pose otherwise. The node brakes every drive when it shuts down.
"""
from __future__ import annotations

import threading
import time
from dataclasses import replace

import can
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.core.controller_settings import (
    FEEDBACK_INERTIA,
    FEEDBACK_INERTIAS,
    LAW,
    SMC_POSTURE,
    ControllerSettings,
    build_controller,
    retune,
)
from mobmanip_ros.core.controllers import (
    MODES,
    ActuatorReference,
    ActuatorState,
    saturate,
)
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics, PlatformDynamics
from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.core.identified_model import load_identified_arm
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.reference_limiter import ReferenceLimiter
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.robot_model import RobotModel
from mobmanip_ros.core.sliding_mode import SlidingModeGains, minimum_boundary_layer
from mobmanip_ros.core.stopping import StoppingTrajectory
from mobmanip_ros.hardware.bus import BusListener, listen, open_buses, send_frames
from mobmanip_ros.hardware.bus_load import check_bus_load
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.feedback import FeedbackTracker, JointSample, joint_velocity_limits
from mobmanip_ros.hardware.protocol import (
    AXIS_ERROR_ESTOP_REQUESTED,
    AxisState,
    CanSimpleCodec,
    ControlMode,
    MessageId,
)
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.loop_health import LoopMonitor
from mobmanip_ros.ros.managed import ManagedNode
from mobmanip_ros.ros.parameters import CAN_SPECS, ParameterSpec, config_path, declare, on_tunable_change

DEFAULT = ControllerSettings(feedback_inertia="coupled",
                             sliding=replace(SlidingModeGains(), boundary_layer=1.0, integral_gain=300.0))
"""The node's defaults: the paper's §5 gains with the robot's extensions (docs/paper-mapping.md §4.2 item 10),
so that a node started without config/hybrid_controller.yaml is not the combination that chatters at 3 ms."""
G = DEFAULT.sliding
TWO_PI = 2.0 * np.pi
SPECS = CAN_SPECS + [
    ParameterSpec(LAW, "hybrid", f"control law, one of {MODES}"),
    ParameterSpec(FEEDBACK_INERTIA, DEFAULT.feedback_inertia, f"the hybrid law's feedback inertia, one of "
                  f"{FEEDBACK_INERTIAS}: Eq. 11's block-diagonal, or the whole body's (core/coupled_inertia.py)"),
    ParameterSpec("identified_parameters", "", "identified-arm YAML for the feed-forward; empty: nominal model"),
    ParameterSpec("smc.alpha", G.alpha, "Eq. 43 alpha", 1e-6, 1e4, tunable=True),
    ParameterSpec("smc.beta", G.beta, "Eq. 43 beta", 1e-6, 1e4, tunable=True),
    ParameterSpec("smc.gamma", G.gamma, "Eq. 43 gamma (> 1)", 1.000001, 10.0, tunable=True),
    ParameterSpec("smc.rho", G.rho, "Eq. 43 rho (0 < rho < 1)", 1e-6, 0.999999, tunable=True),
    ParameterSpec("smc.k0", G.k0, "Eq. 44 switching gain K0 (rad/s^2)", 0.0, 1e4, tunable=True),
    ParameterSpec("smc.kp", G.kp, "Eq. 44 reaching gain k_p (1/s)", 0.0, 1e4, tunable=True),
    ParameterSpec("smc.kd", G.kd, "Eq. 44 damping k_D (1/s)", 0.0, 1e4, tunable=True),
    ParameterSpec("smc.boundary_layer", G.boundary_layer, "sat(s/Phi) boundary layer Phi (rad/s)", 1e-6, 100.0,
                  tunable=True),
    ParameterSpec("smc.epsilon", G.epsilon, "error below which sig(e)^rho turns linear (rad)", 1e-9, 1.0,
                  tunable=True),
    ParameterSpec("smc.integral_gain", G.integral_gain, "k_I of the surface's conditional integral (1/s^2; an "
                  "extension beyond the paper, core/sliding_mode.py; 0: off)", 0.0, 1e5, tunable=True),
    ParameterSpec("smc.integral_limit", G.integral_limit, "share of each actuator's effort limit the surface "
                  "integral may hold (0-1)", 0.0, 1.0, tunable=True),
    ParameterSpec("smc.error_rate_filter", G.error_rate_filter, "time constant of the low-pass on the error rate "
                  "the sliding-mode law uses (s; an extension, core/sliding_mode.py; 0: off)", 0.0, 0.05,
                  tunable=True),
    ParameterSpec(SMC_POSTURE, list(DEFAULT.smc_inertia_posture), "arm posture whose inertia diagonal scales plain "
                  "SMC (rad); empty: robot.yaml's arm.home_posture", -TWO_PI, TWO_PI, length=6, array_of=float,
                  empty_allowed=True),
    ParameterSpec("pid.kp", list(DEFAULT.pid.kp), "PID K_p (N m/rad)", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("pid.ki", list(DEFAULT.pid.ki), "PID K_i (N m/(rad s))", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("pid.kd", list(DEFAULT.pid.kd), "PID K_d (N m s/rad)", 0.0, 1e5, length=10, tunable=True),
    ParameterSpec("pid.integral_limit", list(DEFAULT.pid.integral_limit), "PID integral clamp (N m)", 0.0, 1e5,
                  length=10, tunable=True),
    ParameterSpec("max_state_age", 0.05, "state older than this (s) brakes the robot", 0.001, 10.0),
    ParameterSpec("max_reference_age", 0.05, "reference older than this (s) triggers the safe command", 0.001, 10.0),
    ParameterSpec("safe_mode", "hold", "on a stale reference: hold (stop, then PD to the pose) or brake"),
    ParameterSpec("hold.kp", [0.0] * 4 + [800.0, 800.0, 500.0, 100.0, 100.0, 60.0], "hold stiffness (N m/rad)",
                  0.0, 1e5, length=10, tunable=True),
    ParameterSpec("hold.kd", [1.0] * 4 + [80.0, 80.0, 50.0, 10.0, 10.0, 6.0], "hold damping (N m s/rad)",
                  0.0, 1e5, length=10, tunable=True),
    ParameterSpec("wheel_stop_deceleration", 12.0, "wheel deceleration of every stop (rad/s^2; 1 m/s^2 at the rim)",
                  0.1, 1000.0),
    ParameterSpec("joint_stop_deceleration", 4.0, "arm joint deceleration of a hold's stop (rad/s^2)", 0.1, 1000.0),
    ParameterSpec("reference_wheel_acceleration_limit", 16.0, "largest wheel reference acceleration the law "
                  "tracks (rad/s^2; twice the planner's default)", 0.1, 1000.0),
    ParameterSpec("reference_joint_acceleration_limit", 4.0, "largest arm joint reference acceleration the law "
                  "tracks (rad/s^2; twice the planner's default)", 0.1, 1000.0),
    ParameterSpec("rearm_periods", 25, "consecutive periods of trusted inputs before the drives re-arm", 1, 100000),
    ParameterSpec("max_failed_send_periods", 5, "consecutive periods with a failed CAN send that make a fault",
                  1, 100000),
    ParameterSpec("diagnostics_rate", 5.0, "rate of /diagnostics (Hz)", 0.1, 100.0),
    ParameterSpec("watchdog_rate", 50.0, "rate of the check that runs the safe command when feedback stops (Hz)",
                  1.0, 2000.0),
]
BRAKE, HOLD, ACTIVE, FAULT = "brake", "hold", "active", "fault"
REFERENCE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE)
"""Only the newest reference: one that waited behind others in a queue is old by the time it is read."""
WHEELS, ARM = slice(0, 4), slice(4, 10)
"""The actuators of each bus in the 10-actuator order."""
ARMED_MODES = (HOLD, ACTIVE)
STOP_SETTLE = 0.2
"""s the wheels are held at zero speed after their ramp ends, before they go IDLE."""
ARMING_GRACE_HEARTBEATS = 2.5
"""A drive's heartbeat this many heartbeat periods after it was armed must say CLOSED_LOOP_CONTROL."""
INACTIVE_REASON = "inactive: activate the node (lifecycle) to arm the drives"
ESTOP_REASON = ("emergency stop (~/estop): every drive disarmed by Estop; ~/clear_estop, then activate the node, "
                "re-arms")
CLEAR_ERRORS_SETTLE = 1.5
"""Heartbeat periods after a Clear_Errors in which heartbeats may still carry the cleared errors."""
REARM_GAP_FACTOR = 2.0
"""A gap between samples over this many max_state_age restarts the re-arming count (a loaded machine's
shorter hiccups do not keep the robot from ever re-arming)."""
ARMING = "arming"
SHUTDOWN_STOP_LIMIT = 3.0
"""s the shutdown waits at most for the wheels' ramp (30 rad/s at the slowest deceleration allowed takes longer)."""


RENAMED = {"mode": LAW, "smc_inertia_posture": SMC_POSTURE,
           **{old: f"smc.{old}" for old in ("alpha", "beta", "gamma", "rho", "k0", "kp", "kd", "boundary_layer",
                                             "epsilon")},
           **{f"pid_{name}": f"pid.{name}" for name in ("kp", "ki", "kd", "integral_limit")},
           "hold_kp": "hold.kp", "hold_kd": "hold.kd", "enable_on_start": "initial_state (lifecycle)"}
"""Parameters of earlier releases: set in a params file they would be ignored without a word, so they are
refused with their new name."""


class HybridControllerNode(ManagedNode):
    NODE_NAME = "hybrid_controller"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        old = sorted(set(RENAMED) & set(self._parameter_overrides))
        if old:
            raise ConfigError("hybrid_controller: parameter(s) renamed: " + ", ".join(f"{n} is now {RENAMED[n]}"
                                                                                      for n in old))
        p = self.params = declare(self, SPECS)
        if p[LAW] not in MODES:
            raise ValueError(f"hybrid_controller: {LAW} must be one of {MODES}, got {p[LAW]!r}")
        if p["safe_mode"] not in (HOLD, BRAKE):
            raise ValueError(f"hybrid_controller: safe_mode must be hold or brake, got {p['safe_mode']!r}")
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        layout = load_drive_layout(config_path(p["drives_config"], "drives.yaml"), robot.actuator_names)
        for warning in check_bus_load(layout, p["control_rate"]):
            self.get_logger().warning(warning)
        self.dt = 1.0 / p["control_rate"]
        detection = p["max_state_age"] + 1.0 / p["watchdog_rate"]
        if detection >= layout.command_timeout:
            raise ConfigError(f"hybrid_controller: max_state_age + 1/watchdog_rate = {detection:.3f} s must be below "
                              f"the drives' command_timeout ({layout.command_timeout} s, drives.yaml): the drives "
                              "would time out and coast before the controller noticed stale feedback")
        pl = robot.platform
        self.arm = ArmDynamics(RobotModel.from_config(robot).arm)
        combined = CombinedDynamics(PlatformDynamics(robot, MecanumKinematics(pl.wheel_radius, pl.half_wheelbase,
                                                                              pl.half_track)), self.arm)
        self.controller = self._make_controller(robot, combined)
        self._wheel_mode = combined.platform.internal_mode()
        self.limits = robot.effort_limits
        self.names = robot.actuator_names
        velocity_limits = np.concatenate([np.full(4, pl.wheel_velocity_limit), robot.arm.velocity_limit])
        self.limiter = ReferenceLimiter(velocity_limits, np.concatenate([
            np.full(4, p["reference_wheel_acceleration_limit"]), np.full(6, p["reference_joint_acceleration_limit"])]),
            self.dt)
        self._stop_deceleration = np.concatenate([np.full(4, p["wheel_stop_deceleration"]),
                                                  np.full(6, p["joint_stop_deceleration"])])
        self._hold_kp, self._hold_kd = np.array(p["hold.kp"]), np.array(p["hold.kd"])
        # (reference, stamp, arrival, the instant it is for: stamp + time_from_start)
        self._reference: tuple[ActuatorReference, float, float, float] | None = None
        self._state_stamps = np.zeros(10)      # s (wall): each actuator's sample in the state the cycle uses
        self._codec = CanSimpleCodec()
        self._drives = layout.drives
        self._channels = {"wheels": p["wheel_bus_channel"], "arm": p["arm_bus_channel"]}
        self._bitrate = layout.bitrate
        self._buses: dict[str, can.BusABC] = {}
        self._listener: BusListener | None = None
        self._trackers = {b: FeedbackTracker(layout.on_bus(b), self._codec,
                                             joint_velocity_limits(robot, layout.on_bus(b)), feedback_period=self.dt)
                          for b in self._channels}
        self._samples: dict[str, JointSample | None] = {"wheels": None, "arm": None}
        self._arming_grace = ARMING_GRACE_HEARTBEATS / layout.heartbeat_rate
        self._lock = threading.RLock()
        self.mode = BRAKE
        self.reason = "waiting for state and reference"
        self._latch: str | None = INACTIVE_REASON    # why brake is latched (None: active, may arm)
        self._good_periods = 0
        self._trusted_stamp = float("-inf")      # the arm sample the debounce counted last
        self._armed = {"wheels": False, "arm": False}       # drives asked for closed loop (wall time below)
        self._armed_at = {"wheels": float("inf"), "arm": float("inf")}
        self._errors_cleared_at = float("-inf")
        self._estop_cleared_at = float("-inf")
        self._heartbeat_period = 1.0 / layout.heartbeat_rate
        self._drive_faults: dict[str, str] = {}
        self._refusal = ""                       # the law refused its input last period
        self._law_sample_stamp = float("nan")    # the arm sample the law last ran on
        self._sent_torque = np.zeros(10)         # the torque of the law's last run
        self._failed_send_periods = 0
        self._send_failed = ""                  # this period's failed send, if any
        self._last_send_error = ""
        self._stop: StoppingTrajectory | None = None       # the hold's stop, or the wheels' ramp in brake
        self._stop_started = 0.0
        self._last_state = (np.zeros(10), np.zeros(10))   # newest measured (positions, velocities)
        self._saturated = 0
        self.callback_errors = 0                 # exceptions caught in the receive callback (a bug if not 0)
        self._limited_periods = 0
        self._largest_excess = 0.0
        self._cycle_times: list[float] = []
        self._loop = LoopMonitor(p["control_rate"])
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._effort_pub = self.create_publisher(JointState, topics.EFFORT_COMMAND, 10)
        self._tracking_pub = self.create_publisher(Bool, topics.TRACKING, latched)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(JointTrajectory, topics.REFERENCE, self._on_reference, REFERENCE_QOS)
        self.create_service(Trigger, "~/estop", self._on_estop)
        self.create_service(Trigger, "~/clear_estop", self._on_clear_estop)
        self._last_cycle = time.monotonic()
        self.create_timer(1.0 / p["watchdog_rate"], self._watchdog)
        self.create_timer(1.0 / p["diagnostics_rate"], self._publish_diagnostics)
        self._publish_tracking()
        on_tunable_change(self, SPECS, self.params, self._retune)
        self.context.on_shutdown(self._stop_listening)

    # -- lifecycle ---------------------------------------------------------------------------------------------
    def configure(self) -> None:
        wanted = (MessageId.GET_ENCODER_ESTIMATES, MessageId.HEARTBEAT)
        self._buses = open_buses(self.params["can_interface"], self._channels, self._bitrate, message_ids=wanted)
        self._listener = listen(self._buses, self._on_frame, self._receive_failed)

    def activate(self) -> None:
        """Clear every drive's errors, then arm on trusted inputs (``rearm_periods``). Refused while an emergency
        stop is latched, here or in a drive's heartbeat (a restarted controller knows it only from there):
        ``~/clear_estop`` is the explicit reset."""
        estopped = self._estopped_drives()
        if self._latch == ESTOP_REASON or estopped:
            raise ValueError("emergency stop latched" + (f" in {', '.join(estopped)}" if estopped else "")
                             + ": call ~/clear_estop first")
        with self._lock:
            was = "; ".join(v for v in (self._latch, *self._drive_faults.values()) if v and v != INACTIVE_REASON)
            failed = self._clear_errors()
            if failed:
                raise can.CanError(f"Clear_Errors not sent ({failed}); the drives stay idle")
            self._latch = None
            self._drive_faults = {}
            self._failed_send_periods = 0
            # A heartbeat already on its way when the drive took Clear_Errors still carries the old error.
            self._errors_cleared_at = time.time() + CLEAR_ERRORS_SETTLE * self._heartbeat_period
            self._good_periods = 0
            self._enter(BRAKE, "activated: arming on trusted inputs", time.monotonic())   # out of a fault
        self.get_logger().info("drives' errors cleared; arming after " f"{self.params['rearm_periods']} periods of "
                               "fresh state and reference" + (f" (was: {was})" if was else ""))

    def deactivate(self) -> None:
        """Brake now and return once every drive is IDLE: the arm stopped (under torque if its state is fresh,
        else on its brakes at once), the wheels ramped to rest by their own loop. Latched until activate."""
        with self._lock:
            if self._latch != ESTOP_REASON:       # deactivating does not hide an emergency stop
                self._latch = INACTIVE_REASON
            if not self._buses:
                return
            self._cycle_locked(scheduled=False)
        self._wait_until_idle()

    def _wait_until_idle(self) -> None:
        """The brake's stop runs on (feedback-driven cycles, or cycles run here when the feedback stops) until
        every drive is IDLE; whatever is still armed with no stop running it, or after SHUTDOWN_STOP_LIMIT, goes
        IDLE then."""
        deadline = time.monotonic() + SHUTDOWN_STOP_LIMIT
        while any(self._armed.values()) and self._stop is not None and time.monotonic() < deadline:
            time.sleep(self.dt)
            if time.monotonic() - self._last_cycle > 1.5 * self.dt:
                self._cycle()
        with self._lock:
            for bus in self._buses:
                if self._armed[bus]:
                    self._disarm(bus)

    def _estopped_drives(self) -> list[str]:
        """Drives whose latest heartbeat (since the last ``~/clear_estop``) says ESTOP_REQUESTED."""
        return [joint for tracker in self._trackers.values() for joint, _state, error, stamp in tracker.axis_status()
                if error & AXIS_ERROR_ESTOP_REQUESTED and stamp > self._estop_cleared_at]

    def cleanup(self) -> None:
        """Stop before the buses close: the arm on its brakes, the wheels ramped to rest by their own loop, IDLE."""
        self._stop_listening()
        with self._lock:
            now = time.monotonic()
            if self._armed["wheels"]:
                self._start_stop(now, arm_controlled=False)
                while self._stop is not None and time.monotonic() - now < SHUTDOWN_STOP_LIMIT:
                    time.sleep(self.dt)
                    self._continue_stop(time.monotonic(), None)
            for bus in self._buses:
                self._disarm(bus)
            for bus in self._buses.values():
                bus.shutdown()
            self._buses = {}
            self._samples = {"wheels": None, "arm": None}

    def _clear_errors(self) -> str:
        """Clear_Errors to every drive (lock held); the failed send's reason, or ''."""
        self._send_failed = ""
        self._send({bus: [self._codec.encode_clear_errors(d.node_id) for d in self._drives if d.bus == bus]
                    for bus in self._buses})
        return self._send_failed

    def _stop_listening(self) -> None:
        if self._listener is not None:
            self._listener.stop()
            self._listener = None

    def _make_controller(self, robot, combined: CombinedDynamics):
        p = self.params
        settings = ControllerSettings.from_parameters(p)
        gains = settings.sliding
        if p[LAW] != "pid" and gains.boundary_layer < minimum_boundary_layer(gains, self.dt):
            self.get_logger().warning(f"boundary_layer {gains.boundary_layer} is below "
                                      f"{minimum_boundary_layer(gains, self.dt):.3f} for {1 / self.dt:.0f} Hz: "
                                      "the sampled sliding mode will chatter")
        identified = (load_identified_arm(p["identified_parameters"], self.arm, robot.arm.joint_names)
                      if p["identified_parameters"] and p[LAW] == "hybrid" else None)
        if identified is not None:
            self.get_logger().info(f"feed-forward from identified parameters {p['identified_parameters']}")
        return build_controller(settings, combined, robot, identified)

    def _retune(self, changes: dict) -> None:
        """New gains from ``ros2 param set``, checked as a whole, applied between two control cycles (the
        cycle holds the same lock) and in place: the law keeps its state, a PID its integral's torque."""
        p = {**self.params, **changes}
        settings = ControllerSettings.from_parameters(p)      # ValueError: e.g. gamma <= 1 with the rest
        if p[LAW] != "pid" and settings.sliding.boundary_layer < minimum_boundary_layer(settings.sliding, self.dt):
            raise ValueError(f"boundary_layer {settings.sliding.boundary_layer} is below "
                             f"{minimum_boundary_layer(settings.sliding, self.dt):.3f}, the least that does not "
                             f"chatter at {1 / self.dt:.0f} Hz with these gains")
        with self._lock:
            if self.mode not in ARMED_MODES:
                self.controller.reset()          # unarmed, the law holds nothing (the next arming resets it anyway)
            retune(self.controller, settings)
            self._hold_kp, self._hold_kd = np.array(p["hold.kp"]), np.array(p["hold.kd"])

    # -- inputs ------------------------------------------------------------------------------------------------
    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            if len(msg.points) != 1:
                raise ValueError(f"{len(msg.points)} points (need 1)")
            if len(set(msg.joint_names)) != len(msg.joint_names):
                raise ValueError("duplicate joint names")
            point = msg.points[0]
            arrays = [conversions.ordered(msg.joint_names, values, self.names)
                      for values in (point.positions, point.velocities, point.accelerations)]
            if any(a is None or not np.isfinite(a).all() for a in arrays):
                raise ValueError("missing joints or non-finite values")
            stamp = conversions.seconds_from_stamp(msg.header.stamp)
            if stamp <= 0:
                raise ValueError("no header stamp (it is what the reference's age is taken from)")
            ahead = stamp - self._ros_now()
            if ahead > self.params["max_reference_age"]:
                raise ValueError(f"stamped {ahead:.3f} s in the future: the planner's clock and this one disagree")
            lead = conversions.seconds_from_duration(point.time_from_start)
            if abs(lead) > self.params["max_reference_age"]:
                raise ValueError(f"time_from_start {lead:.3f} s: a point for an instant further than "
                                 f"max_reference_age ({self.params['max_reference_age']} s) from its stamp")
        except (ValueError, TypeError) as exc:
            self.get_logger().warning(f"reference ignored: {exc}", throttle_duration_sec=1.0)
            return
        with self._lock:
            self._reference = (ActuatorReference(*arrays), stamp, time.monotonic(), stamp + lead)

    def _ros_now(self) -> float:
        """s on the node's clock, the one the planner stamps its references with (ROS time under use_sim_time)."""
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_estop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Emergency stop: ODrive's Estop frame to every drive before the reply (each disarms at once with
        ESTOP_REQUESTED, latched in the drive until Clear_Errors), brake latched and the node deactivated."""
        if not self._buses:
            response.success, response.message = False, f"{self.lifecycle_state}: no bus open, nothing to stop"
            return response
        with self._lock:
            failed = []
            for bus in self._buses:
                self._send_failed = ""
                self._send({bus: [self._codec.encode_estop(d.node_id) for d in self._drives if d.bus == bus]})
                if self._send_failed:        # its drives may still run: left armed, so the brake below acts
                    failed.append(self._send_failed)
                else:
                    self._armed[bus], self._armed_at[bus] = False, float("inf")
            if not failed:
                self._stop = None
            self._latch = ESTOP_REASON
            self._cycle_locked(scheduled=False)
            response.success = not failed
            response.message = "; ".join(failed) or f"{self.mode}: {self.reason}"
        self.get_logger().error(f"emergency stop: {response.message}")
        if self.is_active:
            self.trigger_deactivate()
        return response

    def _on_clear_estop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """The explicit reset of an emergency stop, while inactive: the latch here and the drives' errors
        (Clear_Errors); the drives stay idle until the node is activated."""
        if self.is_active or not self._buses:
            response.success = False
            response.message = f"{self.lifecycle_state}: clear an emergency stop while inactive (deactivate first)"
            return response
        with self._lock:
            failed = self._clear_errors()
            if failed:
                response.success, response.message = False, failed
                return response
            if self._latch == ESTOP_REASON:
                self._latch = INACTIVE_REASON
            self._estop_cleared_at = time.time() + CLEAR_ERRORS_SETTLE * self._heartbeat_period
            self._cycle_locked(scheduled=False)
        response.success, response.message = True, "emergency stop cleared; the drives stay idle until activate"
        self.get_logger().warning(response.message)
        return response

    # -- output ------------------------------------------------------------------------------------------------
    def _send(self, frames_by_bus: dict[str, list[tuple[int, bytes]]]) -> None:
        for bus, frames in frames_by_bus.items():
            try:
                send_frames(self._buses[bus], frames)
            except can.CanError as exc:
                self._send_failed = self._last_send_error = f"CAN send on {bus} failed: {exc}"
                self.get_logger().error(self._send_failed, throttle_duration_sec=1.0)

    def _arm(self, bus: str) -> None:
        """Torque mode, a zero torque setpoint, then closed loop for every drive of ``bus`` (an ODrive keeps
        its last input_torque across IDLE: armed without the zero, it would apply an old command)."""
        frames = []
        for d in self._drives:
            if d.bus == bus:
                frames += [self._codec.encode_controller_mode(d.node_id), self._codec.encode_torque(d.node_id, 0.0),
                           self._codec.encode_axis_state(d.node_id, AxisState.CLOSED_LOOP_CONTROL)]
        self._send({bus: frames})
        self._armed[bus], self._armed_at[bus] = True, time.time()

    def _disarm(self, bus: str) -> None:
        self._send({bus: [self._codec.encode_axis_state(d.node_id, AxisState.IDLE)
                          for d in self._drives if d.bus == bus]})
        self._armed[bus], self._armed_at[bus] = False, float("inf")

    def _start_stop(self, now: float, arm_controlled: bool) -> None:
        """The brake's stop from the last measured state: the wheels to velocity control, ramped down by their own
        loop; the arm either along the same stop under torque (``arm_controlled``) or IDLE on its brakes now."""
        position, velocity = self._last_state
        self._stop = StoppingTrajectory(position, velocity, self._stop_deceleration)
        self._stop_started = now
        if not arm_controlled:
            self._disarm("arm")
        if self._armed["wheels"]:
            self._send({"wheels": [self._codec.encode_controller_mode(d.node_id, ControlMode.VELOCITY_CONTROL)
                                   for d in self._drives if d.bus == "wheels"]})
        self._continue_stop(now, self._last_state if arm_controlled else None)

    def _continue_stop(self, now: float, actuators: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        """One period of the brake's stop; each group goes IDLE once at rest for STOP_SETTLE (an arm that was at
        rest, or whose state is not fresh, at once). Returns the arm torques sent (zeros when none)."""
        torque = np.zeros(10)
        if self._stop is None:
            return torque
        t = now - self._stop_started
        if self._armed["arm"]:
            arm_stop = self._stop.duration_of(ARM)
            if actuators is None or t > arm_stop + (STOP_SETTLE if arm_stop > self.dt else 0.0):
                self._disarm("arm")
            else:
                torque[ARM] = self._hold_torque(*actuators, now)[ARM]
                self._send({"arm": [self._codec.encode_torque(d.node_id, d.motor_torque(float(tau)))
                                    for d, tau in zip(self._drives[ARM], torque[ARM], strict=True)]})
        if self._armed["wheels"]:
            if t > self._stop.duration_of(WHEELS) + STOP_SETTLE:
                self._disarm("wheels")
            else:
                speed = self._stop.sample(t).velocity
                self._send({"wheels": [self._codec.encode_velocity(d.node_id, d.motor_turns(float(v)))
                                       for d, v in zip(self._drives[WHEELS], speed[WHEELS], strict=True)]})
        if not (self._armed["arm"] or self._armed["wheels"]):
            self._stop = None
        return torque

    def _enter(self, mode: str, reason: str, now: float, state_fresh: bool = False) -> None:
        """Change mode, starting the new one from the measured state (one transition per period at most).
        Brake from an armed mode with fresh state stops the arm under control (then IDLE); without fresh state,
        and in a fault, the arm goes IDLE on its brakes at once."""
        if mode != self.mode or (reason != self.reason and not reason.startswith(ARMING)):
            if mode == ACTIVE:
                self.get_logger().info(f"{mode}: {reason}")
            else:
                self.get_logger().warning(f"{mode}: {reason}")
        previous, self.mode, self.reason = self.mode, mode, reason
        if mode == previous:
            return
        position, velocity = self._last_state
        if mode in ARMED_MODES:
            self._law_sample_stamp = float("nan")        # the new mode's first cycle runs the law
            if previous not in ARMED_MODES:     # a new arming starts the law afresh; between hold and active
                self.controller.reset()         # its integral keeps holding the payload
            else:
                self.controller.resume()        # and its rate filter restarts from the measured rate
            for bus in self._buses:
                if previous not in ARMED_MODES or not self._armed[bus]:
                    self._arm(bus)
            if mode == ACTIVE:
                self.limiter.reset(position, velocity)
                self._stop = None
            else:
                self._stop = StoppingTrajectory(position, velocity, self._stop_deceleration)
                self._stop_started = now
        elif previous in ARMED_MODES:
            self._start_stop(now, arm_controlled=mode == BRAKE and state_fresh)
        elif mode == FAULT and self._armed["arm"]:
            self._disarm("arm")             # a fault during a controlled stop ends it on the brakes
        self._publish_tracking()

    def _send_torques(self, torque: np.ndarray) -> None:
        frames: dict[str, list[tuple[int, bytes]]] = {"wheels": [], "arm": []}
        for d, tau in zip(self._drives, torque, strict=True):
            frames[d.bus].append(self._codec.encode_torque(d.node_id, d.motor_torque(float(tau))))
        self._send(frames)

    def _publish_tracking(self) -> None:
        self._tracking_pub.publish(Bool(data=self.mode == ACTIVE))

    def _on_frame(self, bus: str, msg: can.Message) -> None:
        """Notifier thread: decode feedback; a complete arm sample runs the control cycle."""
        try:
            tracker = self._trackers[bus]
            if tracker.ingest(msg.arbitration_id, bytes(msg.data), msg.timestamp, is_extended=msg.is_extended_id,
                              is_remote=msg.is_remote_frame, is_error_frame=msg.is_error_frame):
                sample = self._samples[bus] = tracker.take_sample()
                if sample.rebaselined.any():
                    self._position_jumped(bus, sample)
                if bus == "arm":
                    self._cycle()
        except Exception as exc:  # noqa: BLE001 - the receive thread must survive; the watchdog brakes
            self.callback_errors += 1
            self.get_logger().error(f"control cycle failed: {exc!r}", throttle_duration_sec=1.0)

    def _position_jumped(self, bus: str, sample: JointSample) -> None:
        """A drive's position jumped and its tracker adopted the new one: its encoder cannot be trusted."""
        with self._lock:
            for d, jumped in zip([d for d in self._drives if d.bus == bus], sample.rebaselined, strict=True):
                if jumped:
                    self._drive_faults[d.joint] = (f"{d.joint} ({self._channels[bus]}:{d.node_id}): position jumped "
                                                   "and was re-baselined; its encoder cannot be trusted")

    def _measured(self, now: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(positions, velocities) of the 10 actuators if both buses' samples are fresh, else None."""
        wheels, arm = self._samples["wheels"], self._samples["arm"]     # read once: the receive threads renew them
        if wheels is None or arm is None or now - min(wheels.stamp, arm.stamp) > self.params["max_state_age"]:
            return None
        self._state_stamps = np.repeat([wheels.stamp, arm.stamp], (4, 6))
        return np.concatenate([wheels.position, arm.position]), np.concatenate([wheels.velocity, arm.velocity])

    def _receive_failed(self, exc: Exception) -> None:
        self.get_logger().error(f"CAN receive failed: {exc!r}", throttle_duration_sec=1.0)

    def _check_drives(self, now_wall: float) -> None:
        """Record a fault per drive that reports an axis error, or left closed loop while armed (heartbeats)."""
        for bus, tracker in self._trackers.items():
            drives = [d for d in self._drives if d.bus == bus]
            for d, (joint, state, error, stamp) in zip(drives, tracker.axis_status(), strict=True):
                if not stamp > self._errors_cleared_at:
                    continue          # no heartbeat since the last Clear_Errors
                where = f"{joint} ({self._channels[bus]}:{d.node_id})"
                if error:
                    self._drive_faults[joint] = f"{where}: axis error 0x{error:x}"
                elif (self._armed[bus] and stamp > self._armed_at[bus] + self._arming_grace
                      and state != AxisState.CLOSED_LOOP_CONTROL):
                    self._drive_faults[joint] = f"{where}: left closed loop (axis state {state})"
        if self._failed_send_periods >= self.params["max_failed_send_periods"]:
            self._drive_faults["can"] = f"{self._failed_send_periods} periods of failed sends: {self._last_send_error}"

    def _hold_torque(self, position: np.ndarray, velocity: np.ndarray, now: float) -> np.ndarray:
        """Gravity plus a PD to the hold's stop, which starts at the state the hold began in, plus what the law's
        integral held when the hold began (frozen), so that leaving the law drops none of the payload. The wheels'
        PD is scaled to the inertia of the mode that moves only them (``WheelInternalMode``)."""
        target = self._stop.sample(now - self._stop_started)
        torque = self._hold_kp * (target.position - position) + self._hold_kd * (target.velocity - velocity)
        self._wheel_mode.apply_to_actuators(torque)
        torque[4:] += self.arm.gravity(position[4:])
        return torque + self.controller.held_torque(position)

    def _watchdog(self) -> None:
        """No feedback-driven cycle for 1.5 control periods: run one, which finds the state stale and acts on it.
        A latched fault (already braking) deactivates the node: activate is the way back, as after an Estop."""
        if not self._buses:
            return
        if time.monotonic() - self._last_cycle > 1.5 * self.dt:
            self._cycle()
        if self.mode == FAULT and self.is_active:
            self.get_logger().error(f"deactivating on a fault: {self.reason}")
            self.trigger_deactivate()

    def _cycle(self) -> None:
        with self._lock:
            self._cycle_locked()

    def _count_trusted_sample(self) -> None:
        """Debounce: one more trusted period per new arm sample that came within REARM_GAP_FACTOR max_state_age
        of the one before; a longer gap starts the count again (a watchdog cycle in a gap is not a trusted
        period, and a gap between two of them would otherwise go unseen)."""
        stamp = self._samples["arm"].stamp
        if stamp == self._trusted_stamp:
            return
        gap = stamp - self._trusted_stamp
        self._good_periods = self._good_periods + 1 if gap <= REARM_GAP_FACTOR * self.params["max_state_age"] else 1
        self._trusted_stamp = stamp

    def _wanted_mode(self, state_fresh: bool, reference_fresh: bool) -> tuple[str, str]:
        if self._latch == ESTOP_REASON:     # the drives' ESTOP_REQUESTED errors are its effect, not a new fault
            return BRAKE, self._latch
        if self._drive_faults:
            return FAULT, "; ".join(self._drive_faults.values()) + "; activate the node to clear and re-arm"
        if self._latch:
            return BRAKE, self._latch
        if self._refusal:
            return BRAKE, self._refusal
        if not state_fresh:
            return BRAKE, "measured state missing or stale"
        if not reference_fresh and self.params["safe_mode"] == BRAKE:
            return BRAKE, "reference missing or stale"
        if not reference_fresh:
            return HOLD, "reference missing or stale"
        return ACTIVE, f"tracking ({self.params[LAW]})"

    def _cycle_locked(self, scheduled: bool = True) -> None:
        start = time.perf_counter()
        now = time.monotonic()
        elapsed = min(max(now - self._last_cycle, 1e-4), 4.0 * self.dt)
        self._last_cycle = now
        if scheduled:
            self._loop.tick(now)
        now_wall = time.time()
        actuators = self._measured(now_wall)
        if actuators is not None:
            self._last_state = actuators
        # Fresh by its stamp and by its arrival: a wall-clock step cannot keep an old reference fresh.
        age_limit = self.params["max_reference_age"]
        reference_fresh = (self._reference is not None and self._ros_now() - self._reference[1] <= age_limit
                           and now - self._reference[2] <= age_limit)
        self._failed_send_periods = self._failed_send_periods + 1 if self._send_failed else 0
        self._send_failed = ""
        self._check_drives(now_wall)
        mode, reason = self._wanted_mode(actuators is not None, reference_fresh)
        if mode not in ARMED_MODES:
            self._good_periods = 0
        elif self.mode not in ARMED_MODES:
            self._count_trusted_sample()
            needed = self.params["rearm_periods"]
            if self._good_periods < needed:
                mode, reason = self.mode, f"{ARMING}: inputs trusted for {self._good_periods} of {needed} periods"
        changed = mode != self.mode
        self._enter(mode, reason, now, state_fresh=actuators is not None)
        if mode == BRAKE:
            self._refusal = ""
        torque = np.zeros(10)
        if mode in ARMED_MODES:
            # The law runs on new samples only: a watchdog cycle between samples would extrapolate nothing and
            # push on an error that grows only because the state is old. It repeats the last command instead (what
            # the drives apply anyway), which keeps their watchdogs fed until this controller decides the state is
            # stale: a stall of a process is the controller's to handle, not a drive fault.
            if self._samples["arm"].stamp == self._law_sample_stamp:
                self._send_torques(self._sent_torque)
                return
            self._law_sample_stamp = self._samples["arm"].stamp
            torque = self._armed_torque(actuators, now, elapsed)
        elif not changed:
            torque = self._continue_stop(now, actuators)
        if self._effort_pub.get_subscription_count():    # (a publish nobody takes costs ~0.05 ms here)
            self._effort_pub.publish(conversions.joint_state(self.get_clock().now().to_msg(), self.names,
                                                             effort=torque))
        self._cycle_times.append(time.perf_counter() - start)

    def _armed_torque(self, actuators: tuple[np.ndarray, np.ndarray], now: float, elapsed: float) -> np.ndarray:
        """The period's torque in hold or active, sent; brakes instead (from the next period) if it is unusable."""
        position, velocity = actuators
        try:
            if self.mode == ACTIVE:
                wanted = self._reference[0].shifted(self._reference_lag())
                limited = self.limiter.step(wanted.position, wanted.velocity, wanted.acceleration, elapsed)
                if limited.limited:
                    self._limited_periods += 1
                    self._largest_excess = max(self._largest_excess, limited.excess)
                torque = self.controller.compute(ActuatorState(position, velocity), ActuatorReference(
                    limited.position, limited.velocity, limited.acceleration), self.dt).torque
            else:
                torque = self._hold_torque(position, velocity, now)
        except ValueError as exc:
            return self._refuse(f"controller refused its input: {exc}")
        if not np.isfinite(torque).all():
            return self._refuse("non-finite torque")
        torque, clipped = saturate(torque, self.limits)
        self._saturated += clipped
        self._send_torques(torque)
        self._sent_torque = torque
        return torque

    def _reference_lag(self) -> np.ndarray:
        """Per actuator, s from the instant the reference is for to its bus's sample (each on its own clock, so
        taken as their ages now): the planner's reference is a period ahead of the sample it stepped on, the law
        usually meets it with the arm sample after, and the wheels' sample may be a period older or not; a late
        planner step or a wheel sample that came first must not show up as a jump of the error."""
        reference_age, now = self._ros_now() - self._reference[3], time.time()
        bound = self.params["max_reference_age"]     # (a stale sample would be further: the state check brakes)
        return np.clip(reference_age - (now - self._state_stamps), -bound, bound)   # the samples of the state used

    def _refuse(self, reason: str) -> np.ndarray:
        """The law cannot be trusted with this input: zero torque now, brake from the next period (one transition
        per period), re-arm after the debounce as after stale data."""
        self._refusal = reason
        torque = self._sent_torque = np.zeros(10)
        self._send_torques(torque)
        return torque

    def _drive_level(self, joint: str, state: int, heartbeat: float, bus: str) -> tuple[bytes, str]:
        """A drive's diagnostic level from its state: ERROR with its fault, STALE when its heartbeat is older
        than the arming grace (or never came), WARN when idle while its bus is armed, else OK."""
        fault = self._drive_faults.get(joint)
        if fault:
            return diagnostics.ERROR, fault
        age = time.time() - heartbeat
        if not age <= self._arming_grace:
            return diagnostics.STALE, "no heartbeat" + (f" for {age:.2f} s" if age == age else " yet")
        if self._armed[bus] and state != AxisState.CLOSED_LOOP_CONTROL:
            return diagnostics.WARN, f"axis state {state} while armed (arming)"
        return diagnostics.OK, "ok"

    def _publish_diagnostics(self) -> None:
        with self._lock:
            times = np.array(self._cycle_times[-500:]) * 1e3
            self._cycle_times = []
            loop = self._loop.report()
            stamp = self.get_clock().now().to_msg()
            level = {ACTIVE: diagnostics.OK, HOLD: diagnostics.WARN, BRAKE: diagnostics.WARN,
                     FAULT: diagnostics.ERROR}[self.mode]
            message = f"{self.mode}: {self.reason}"
            if loop.missing and self.mode in ARMED_MODES:
                level, message = max(level, diagnostics.WARN), f"{message}; {loop.summary()}"
            statuses = [diagnostics.status(
                f"{self.get_name()}: control loop", level, message, lifecycle=self.lifecycle_state, mode=self.mode,
                law=self.params[LAW],
                saturated=self._saturated, latched=self._latch or "", callback_errors=self.callback_errors,
                drive_faults=";".join(self._drive_faults.values()),
                reference_limited_periods=self._limited_periods,
                reference_largest_excess=f"{self._largest_excess:.4f}",
                cycle_ms_median=f"{np.median(times):.3f}" if times.size else "nan",
                cycle_ms_max=f"{times.max():.3f}" if times.size else "nan", **loop.values())]
            self._largest_excess = 0.0
            for bus, tracker in self._trackers.items():
                drives = [d for d in self._drives if d.bus == bus]
                for d, (joint, state, error, heartbeat) in zip(drives, tracker.axis_status(), strict=True):
                    level, message = self._drive_level(joint, state, heartbeat, bus)
                    statuses.append(diagnostics.status(
                        f"{self.get_name()}: drive {joint}", level, message,
                        hardware_id=f"{self._channels[bus]}:{d.node_id}", axis_state=state,
                        axis_error=f"0x{error:x}", armed=self._armed[bus]))
            self._publish_tracking()        # under the lock: a mode change cannot be overwritten by an old one
        self._diagnostics_pub.publish(diagnostics.array(stamp, *statuses))


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, HybridControllerNode))


if __name__ == "__main__":
    main()
