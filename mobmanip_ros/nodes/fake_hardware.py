"""``fake_hardware``: the robot's ten drives on the CAN bus, backed by the simulated plant.

Every control period, on a clock thread of its own (a drive's clock is not the
host's executor), the drives take the host frames (axis state, controller
mode, torque commands) that came since the last period, in the order of their
timestamps, and apply each at its timestamp, as a drive's current loop would:
the plant is advanced to that instant under the old torques, then the new
command applies. (Taken at the period rather than on arrival, the plant
follows the same torques, without a wake-up of this process per frame.) Then
the plant is advanced to the present under the torques the powered axes apply
(idle wheels: zero torque; idle arm joints: held by their brakes) and the
drives answer with encoder-estimate, Iq (current from torque by the drives'
true Eq. 38) and heartbeat frames, with the configured noise, latency and
frame loss. On the virtual and unix buses each frame carries its wire time, the
instant the state it reports describes plus the latency (as socketcan stamps a
real drive's frame at reception): a period this process runs late is then a
late sample to the host, not one that seems to have moved too far too fast. (On
vcan the kernel stamps the frames when this process sends them, late or not.)
The plant's clock is monotonic; a host frame's timestamp (wall time) is mapped
onto it and kept between the last advance and now, so a wall-clock step
neither freezes nor jumps the plant.
Ground truth goes to /fake_hardware/ground_truth/{odom,tcp_pose} for tests, in its own frames (``sim/odom``,
``sim/base_link``: the estimate's are odom and base_link).

Managed (``ros.managed``): configure opens the buses; activate starts the drives' clock (they answer and
obey the bus); deactivate stops it and disarms every axis, as drives losing their enable line do (wheels
unpowered, arm joints on their brakes; latched errors stay until Clear_Errors), and the simulated world
pauses with them; cleanup closes the buses.
"""
from __future__ import annotations

import functools
import heapq
import threading
import time

import can
import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from std_srvs.srv import SetBool

from mobmanip_ros.control.loop_health import LoopMonitor
from mobmanip_ros.control.periodic import PeriodicThread
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.bus import TIMESTAMP_PRESERVING_INTERFACES, drain, open_buses, send_frames
from mobmanip_ros.hardware.bus_load import check_bus_load
from mobmanip_ros.hardware.drive_emulator import DriveBusEmulator
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.protocol import CanSimpleCodec, MessageId
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.managed import ManagedNode
from mobmanip_ros.ros.parameters import CAN_SPECS, ParameterSpec, config_path, declare
from mobmanip_ros.sim.disturbances import SlipSchedule
from mobmanip_ros.sim.fake_drives import applied_torques, feedback_frames, step_plant
from mobmanip_ros.sim.plant import MobileManipulatorPlant, PlantParameters
from mobmanip_ros.sim.true_robot import true_robot


@functools.cache
def specs() -> list[ParameterSpec]:
    """The node's parameters. Those that make the fake robot differ from the nominal model default to
    config/fake_hardware.yaml, read on the first call, not at import: a bad file is then the start-up's one
    ``error:`` line, as every other bad configuration is."""
    truth = true_robot()
    return CAN_SPECS + _SPECS_BEFORE_TRUTH + _truth_specs(truth) + _SPECS_AFTER_TRUTH


_SPECS_BEFORE_TRUTH = [
    ParameterSpec("physics_step", 0.004, "largest plant integration sub-step (s)", 1e-4, 0.01),
    ParameterSpec("initial_arm_positions", [], "arm joint positions at start (rad); empty: robot.yaml's "
                  "arm.home_posture", -6.283185307179586, 6.283185307179586, length=6, array_of=float,
                  empty_allowed=True),
    ParameterSpec("initial_base_pose", [0.0, 0.0, 0.0], "platform pose at start (x m, y m, yaw rad)", -1e4, 1e4,
                  length=3),
    ParameterSpec("slip_ratio", [0.8, 0.8, 0.8, 0.8], "slip ratio per wheel inside the slip windows (Eq. 14)",
                  -1.0, 1.0, length=4),
    ParameterSpec("slip_windows", [], "[start, end, ...] pairs of sim time (s) with slip", 0.0, 1e7, array_of=float),
    ParameterSpec("slip_noise_std", 0.0, "std of random extra slip per wheel and period", 0.0, 1.0),
    ParameterSpec("position_noise_std", 0.0, "encoder position noise std (rad)", 0.0, 1.0),
    ParameterSpec("velocity_noise_std", 0.0, "encoder velocity noise std (rad/s)", 0.0, 10.0),
    ParameterSpec("current_noise_std", 0.0, "motor current noise std (A)", 0.0, 10.0),
    ParameterSpec("feedback_latency", 0.0, "delay from plant to bus (s)", 0.0, 1.0),
    ParameterSpec("drop_probability", 0.0, "probability that a feedback frame is lost", 0.0, 1.0),
    ParameterSpec("seed", 1, "random seed of noise, slip and frame loss", 0, 2**31 - 1),
]


def _truth_specs(truth: dict) -> list[ParameterSpec]:
    """The parameters whose defaults are the fake robot's truth (``sim.true_robot``)."""
    return [
        ParameterSpec("payload_mass", truth["payload_mass"], "payload at the flange the nominal model lacks (kg)",
                      0.0, 10.0),
        ParameterSpec("payload_com", truth["payload_com"], "payload centre of mass in the flange frame (m)",
                      -1.0, 1.0, length=3),
        ParameterSpec("calibration_mass", truth["calibration_mass"],
                      "known extra mass at the flange for a current calibration run (kg)", 0.0, 10.0),
        ParameterSpec("calibration_com", truth["calibration_com"], "its centre of mass in the flange frame (m)",
                      -1.0, 1.0, length=3),
        ParameterSpec("arm_viscous_friction", truth["arm_viscous_friction"], "joint viscous friction (N m s/rad)",
                      0.0, 100.0, length=6),
        ParameterSpec("arm_coulomb_friction", truth["arm_coulomb_friction"], "joint Coulomb friction (N m)",
                      0.0, 100.0, length=6),
        ParameterSpec("torque_constant_scale", truth["torque_constant_scale"],
                      "true K_id of Eq. 38 per drive, relative to drives.yaml", 0.5, 2.0, length=10),
        ParameterSpec("torque_offset_error", truth["torque_offset_error"],
                      "true B_id of Eq. 38 per drive minus drives.yaml's (N m)", -10.0, 10.0, length=10),
    ]


_SPECS_AFTER_TRUTH = [
    ParameterSpec("ground_truth_rate", 50.0, "rate of the ground-truth topics (Hz)", 0.1, 1000.0),
    ParameterSpec("diagnostics_rate", 5.0, "rate of /diagnostics (Hz)", 0.1, 100.0),
    ParameterSpec("current_hard_max", [1e4] * 10, "motor current per drive (A, Eq. 38) above which a torque "
                  "command trips the axis with CURRENT_LIMIT_VIOLATION, latched until Clear_Errors (fault "
                  "injection; the default never trips: the plant clips torques to the effort limits, as a real "
                  "drive clamps its current, and test hosts send unclipped torques)", 0.1, 1e4, length=10),
    ParameterSpec("drive_velocity_gain", 1.5, "gain of the drives' own velocity loop (N m s/rad at the joint)",
                  0.0, 100.0),
]
TRUTH_FRAME, TRUTH_CHILD_FRAME = "sim/odom", "sim/base_link"
"""Ground truth's frames: the simulated world's fixed frame (where the platform started, as odometry's odom) and
the true platform. Not odom / base_link, which the odometry's estimate owns: in RViz or a TF tree the two
would be one frame with two poses."""
HOST_COMMANDS = (MessageId.SET_AXIS_STATE, MessageId.SET_CONTROLLER_MODE, MessageId.SET_INPUT_VEL,
                 MessageId.SET_INPUT_TORQUE, MessageId.CLEAR_ERRORS, MessageId.ESTOP, MessageId.GET_ERROR)
"""What a drive listens to: the other drives' feedback is filtered out by the bus."""
MAX_CATCH_UP = 0.2
"""s: a longer stall of the executor is not integrated in one go (the plant would jump). Shorter ones are, in
physics sub-steps: real time does not stop for the fake's executor, and if the plant's clock fell behind the
frames' timestamps, the encoders would seem to move slower than their own velocity estimates say."""
COMMANDS_PER_PERIOD = 256
"""Host frames a bus's drives take per period at most (a host sends one or two per drive); more wait."""
MIN_ADVANCE_FRACTION = 0.5
"""A command within this fraction of a control period of the last plant step applies without a new step."""


def _wall_time(instant: float) -> float:
    """The wall-clock time (s) of a ``time.monotonic()`` instant."""
    return time.time() - (time.monotonic() - instant)


class FakeHardware(ManagedNode):
    NODE_NAME = "fake_hardware"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.params = declare(self, specs())
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        layout = load_drive_layout(config_path(p["drives_config"], "drives.yaml"), robot.actuator_names)
        for warning in check_bus_load(layout, p["control_rate"]):
            self.get_logger().warning(warning)
        self._drives = layout.drives
        # What the drives' current sensors really obey (Eq. 38); the stack converts with drives.yaml's values.
        self._sensing = tuple(d.with_torque_sensing(k, b) for d, k, b in zip(
            layout.drives, p["torque_constant_scale"], p["torque_offset_error"], strict=True))
        self._effort_limit = robot.effort_limits
        self.plant = MobileManipulatorPlant(
            robot, PlantParameters(payload_mass=p["payload_mass"], payload_com=np.array(p["payload_com"]),
                                   calibration_mass=p["calibration_mass"],
                                   calibration_com=np.array(p["calibration_com"]),
                                   arm_viscous_friction=np.array(p["arm_viscous_friction"]),
                                   arm_coulomb_friction=np.array(p["arm_coulomb_friction"])),
            np.array(p["initial_base_pose"]), np.array(p["initial_arm_positions"] or robot.arm.home_posture),
            max_step=p["physics_step"])
        self._rng = np.random.default_rng(p["seed"])
        self.slip = SlipSchedule(np.array(p["slip_ratio"]), p["slip_windows"], p["slip_noise_std"], self._rng)
        self._slip_now = np.zeros(4)
        codec = self._codec = CanSimpleCodec()
        self._bitrate = layout.bitrate
        self._buses: dict[str, can.BusABC] = {}
        limit = dict(zip((d.joint for d in layout.drives), p["current_hard_max"], strict=True))
        self._emulators = {bus: DriveBusEmulator(layout.on_bus(bus), codec, layout.command_timeout,
                                                 p["drive_velocity_gain"], [limit[d.joint] for d in layout.on_bus(bus)])
                           for bus in ("wheels", "arm")}
        self._axes = [a for bus in ("wheels", "arm") for a in self._emulators[bus].axes]
        self._outbox: list[tuple[float, int, str, int, bytes]] = []   # (wire time, sequence, bus, id, data)
        self._sequence = 0
        self._heartbeat_period = 1.0 / layout.heartbeat_rate
        self._next_heartbeat = 0.0
        self._last_advance = time.monotonic()
        self._min_advance = MIN_ADVANCE_FRACTION / p["control_rate"]
        self._torque_integral, self._torque_time = np.zeros(10), 0.0
        self._state_stamp = time.time()   # wall time the plant state describes (ground-truth stamps)
        self._lock = threading.Lock()
        self._drive_clock: PeriodicThread | None = None
        self.periods = 0                          # drive periods run since start
        self.disarmed_in_period: list[int | None] = [None] * 10   # per axis, the period it last went unpowered
        self.context.on_shutdown(self._stop_clock)
        self._truth = conversions.OdometryStream(TRUTH_FRAME, TRUTH_CHILD_FRAME)
        self._odom_pub = self.create_publisher(Odometry, topics.GROUND_TRUTH_ODOM, 10)
        self._tcp_pub = self.create_publisher(PoseStamped, topics.GROUND_TRUTH_TCP, 10)
        self._diagnostics_pub = diagnostics.publisher(self)
        self.create_timer(1.0 / p["ground_truth_rate"], self._publish_ground_truth)
        self._loop = LoopMonitor(p["control_rate"])
        self.create_timer(1.0 / p["diagnostics_rate"], self._publish_diagnostics)
        self._feedback_enabled = True
        self.encoder_offsets = np.zeros(10)     # fault injection (tests): rad added to what each encoder reports
        self.create_service(SetBool, "~/set_feedback_enabled", self._set_feedback_enabled)

    def configure(self) -> None:
        p = self.params
        self._buses = open_buses(p["can_interface"], {"wheels": p["wheel_bus_channel"], "arm": p["arm_bus_channel"]},
                                 self._bitrate, message_ids=HOST_COMMANDS,
                                 preserve_timestamps=p["can_interface"] in TIMESTAMP_PRESERVING_INTERFACES)

    def activate(self) -> None:
        with self._lock:
            for bus in self._buses.values():
                drain(bus, COMMANDS_PER_PERIOD * 64)     # what the host sent while the drives were off is gone
            self._last_advance = time.monotonic()        # the world resumes where it paused
        self._drive_clock = PeriodicThread(1.0 / self.params["control_rate"], self._tick, self._tick_failed,
                                           "fake_hardware clock")
        self._drive_clock.start()

    def deactivate(self) -> None:
        self._stop_clock()
        with self._lock:
            for axis in self._axes:
                axis.disarm()
            self._outbox.clear()         # feedback not yet sent is not sent later as if it were new

    def cleanup(self) -> None:
        for bus in self._buses.values():
            bus.shutdown()
        self._buses = {}

    def _stop_clock(self) -> None:
        if self._drive_clock is not None:
            self._drive_clock.stop()
            self._drive_clock = None

    def applied_torques(self) -> np.ndarray:
        """Joint torques the powered axes apply now, within the actuators' limits."""
        return applied_torques(self._axes, self.plant, self._effort_limit)

    def _advance(self, until: float) -> None:
        """Integrate the plant up to ``until`` (monotonic) under the torques applied since the last advance (lock
        held); an instant within ``MIN_ADVANCE_FRACTION`` of a period of the last advance is not integrated to."""
        dt = min(until - self._last_advance, MAX_CATCH_UP)
        if not dt >= self._min_advance:
            return
        self._last_advance = until
        self._state_stamp = _wall_time(until)
        self._slip_now = self.slip.at(self.plant.state.time)
        tau = step_plant(self._axes, self.plant, self._effort_limit, dt, self._slip_now)
        self._torque_integral += tau * dt
        self._torque_time += dt

    def _received_commands(self, now: float) -> list[tuple[float, str, can.Message]]:
        """The host frames received since the last period, (monotonic instant, bus, frame) in time order: each
        frame's timestamp on the monotonic clock (``now``), kept between the last advance and now."""
        wall_minus_monotonic = time.time() - time.monotonic()
        frames = []
        for name, bus in self._buses.items():
            try:
                frames += [(min(max(msg.timestamp - wall_minus_monotonic, self._last_advance), now), name, msg)
                           for msg in drain(bus, COMMANDS_PER_PERIOD)]
            except can.CanError as exc:
                self.get_logger().error(f"CAN receive on {name} failed: {exc}", throttle_duration_sec=1.0)
        return sorted(frames, key=lambda frame: frame[0])

    def _apply_commands(self, now: float) -> None:
        for instant, bus, msg in self._received_commands(now):
            try:
                self._advance(instant)
                wall_instant = _wall_time(instant)
                answers = self._emulators[bus].handle(msg.arbitration_id, bytes(msg.data), wall_instant,
                                                      is_extended=msg.is_extended_id, is_remote=msg.is_remote_frame)
                for can_id, data in answers:          # Get_Error's answer, with this period's feedback
                    self._sequence += 1
                    heapq.heappush(self._outbox, (wall_instant, self._sequence, bus, can_id, data))
            except Exception as exc:  # noqa: BLE001 - no frame may stop the drives' clock
                self.get_logger().error(f"command frame 0x{msg.arbitration_id:x} failed: {exc!r}",
                                        throttle_duration_sec=1.0)

    def _tick(self) -> None:
        with self._lock:
            self._loop.tick()
            self.periods += 1
            powered = [a.powered for a in self._axes]
            monotonic = time.monotonic()
            self._apply_commands(monotonic)
            self._advance(monotonic)
            now = time.time()
            for emulator in self._emulators.values():
                emulator.enforce_watchdog(now)
            for i, axis in enumerate(self._axes):
                if powered[i] and not axis.powered:
                    self.disarmed_in_period[i] = self.periods
            # The drives' measured current: the mean torque since the last feedback (a filtered Iq, as drives
            # report it), so every sample lines up with the motion the same way.
            tau = self._torque_integral / self._torque_time if self._torque_time > 0 else self.applied_torques()
            self._torque_integral, self._torque_time = np.zeros(10), 0.0
            if self._feedback_enabled:
                self._queue_feedback(now, tau)
            self._flush(now)

    def _tick_failed(self, exc: Exception) -> None:
        self.get_logger().error(f"drive cycle failed: {exc!r}", throttle_duration_sec=1.0)

    def _queue_feedback(self, now: float, tau: np.ndarray) -> None:
        p, s = self.params, self.plant.state
        position = np.concatenate([s.wheel_angle, s.q])
        velocity = np.concatenate([s.wheel_rate, s.q_dot])
        position = position + self._noise("position_noise_std") + self.encoder_offsets
        velocity = velocity + self._noise("velocity_noise_std")
        current_noise = self._noise("current_noise_std")
        due = self._state_stamp + p["feedback_latency"]     # the frames' wire time
        heartbeat = now >= self._next_heartbeat
        if heartbeat:
            self._next_heartbeat = now + self._heartbeat_period
        frames = feedback_frames(self._codec, self._drives, self._sensing, self._axes, position, velocity, tau,
                                 heartbeat, current_noise if isinstance(current_noise, np.ndarray) else None)
        for drive, can_id, data in frames:
            if p["drop_probability"] > 0 and self._rng.random() < p["drop_probability"]:
                continue
            self._sequence += 1
            heapq.heappush(self._outbox, (due, self._sequence, drive.bus, can_id, data))

    def _noise(self, name: str) -> np.ndarray | float:
        std = self.params[name]
        return self._rng.normal(0.0, std, 10) if std > 0 else 0.0

    def _flush(self, now: float) -> None:
        due: dict[str, list[tuple[int, bytes]]] = {bus: [] for bus in self._buses}
        wire_times: dict[str, list[float]] = {bus: [] for bus in self._buses}
        while self._outbox and self._outbox[0][0] <= now:
            wire_time, _, bus, can_id, data = heapq.heappop(self._outbox)
            due[bus].append((can_id, data))
            wire_times[bus].append(wire_time)
        for bus, frames in due.items():
            try:
                if frames:
                    send_frames(self._buses[bus], frames, wire_times[bus])
            except can.CanError as exc:
                self.get_logger().error(f"cannot send feedback on {bus}: {exc}", throttle_duration_sec=1.0)

    def _publish_ground_truth(self) -> None:
        with self._lock:
            stamp = conversions.stamp_from_seconds(self._state_stamp)
            odom = self._truth.message(stamp, self.plant.state.base_pose, self.plant.body_twist(self._slip_now))
            tcp = conversions.pose_stamped(TRUTH_FRAME, stamp, self.plant.tcp_pose())
        self._odom_pub.publish(odom)
        self._tcp_pub.publish(tcp)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            slipping = self.slip.active(self.plant.state.time)
            loop = self._loop.report()
            level, message = (diagnostics.WARN, "wheels slipping") if slipping else (diagnostics.OK, "nominal")
            if loop.missing:
                level, message = diagnostics.WARN, f"{message}; {loop.summary()}"
            status = diagnostics.status(
                diagnostics.task_name(self, "plant"), level, message, sim_time=f"{self.plant.state.time:.3f}",
                slip_active=slipping, slip=" ".join(f"{x:.3f}" for x in self._slip_now),
                feedback_enabled=self._feedback_enabled, drives_powered=sum(a.powered for a in self._axes),
                periods=self.periods,
                **loop.values())
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), status))

    def _set_feedback_enabled(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """Fault injection: stop (or resume) every feedback frame, as a cut cable would."""
        self._feedback_enabled = request.data
        response.success, response.message = True, f"feedback {'enabled' if request.data else 'disabled'}"
        self.get_logger().warning(response.message)
        return response



def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, FakeHardware))


if __name__ == "__main__":
    main()
