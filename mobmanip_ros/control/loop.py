"""The controller's real-time side, with no ROS: its buses, the ten drives, the supervisor and the stack (§4.2).

``ControlLoop`` is what hybrid_controller runs, built from the node's parameters. Each cycle runs on the CAN
receive thread once a wake-up's frames are taken and an arm sample completed (the newest one only), so the
torque goes out with the least delay; a watchdog thread runs the cycle when feedback stops. Its clock is the
wall clock, the one socketcan stamps frames with. It reports through ``emit(kind, *args)``:

* ``("log", level, message)``: info, warning or error lines;
* ``("mode", mode, reason, changes)``: on every mode change of the supervisor (``changes`` counts them);
* ``("torques", [(stamp, torques), ...])``: the commands sent (wall time s, N m), ``torque_batch`` cycles at a
  time, while ``stream_torques(True)``.

The node runs it in a process of its own (``control.isolated``) so that the middleware can never hold it up,
or on its own threads when the bus is python-can's in-process ``virtual`` one (tests, one-process sim).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from typing import Any

import can
import numpy as np

from mobmanip_ros.control.isolated import IsolatedObject
from mobmanip_ros.control.loop_health import LoopMonitor, LoopReport
from mobmanip_ros.control.periodic import PeriodicThread
from mobmanip_ros.control.realtime import demotion, use_fifo
from mobmanip_ros.control.stack import sampling_problem, stack_from_parameters
from mobmanip_ros.control.supervisor import ARMED_MODES, FAULT, Supervisor, SupervisorSettings, TimedReference
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.bus import BusListener, listen, open_buses, send_frames
from mobmanip_ros.hardware.bus_load import check_bus_load
from mobmanip_ros.hardware.drive_set import DriveSet
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.protocol import AxisState, MessageId

SHUTDOWN_STOP_LIMIT = 3.0
"""s a stop waits at most for the wheels' ramp (30 rad/s at the slowest deceleration allowed takes longer)."""
LOG_THROTTLE = 1.0
"""s between two lines of the same repeating error."""
TORQUE_BATCH = 10
"""Cycles of commands per ``torques`` event from a control process: 25 events a second, so a node that does
not read for 10 s still finds every command in the socket's buffer (one a cycle: about 1 s)."""
TORQUE_BATCH_AGE = 0.04
"""s: a batch goes out once its first command is this old, however few it holds (watchdog cycles come at
50 Hz): /effort_command stays within 40 ms and a cycle of the drives."""
FEEDBACK_IDS = (MessageId.GET_ENCODER_ESTIMATES, MessageId.HEARTBEAT, MessageId.SET_CONTROLLER_MODE)
Emit = Callable[..., None]


@dataclass(frozen=True)
class DriveReport:
    """One drive's state for /diagnostics: ``level`` is ok, warn, error or stale."""

    joint: str
    hardware_id: str
    level: str
    message: str
    axis_state: int
    axis_error: int
    armed: bool


@dataclass(frozen=True)
class ControlReport:
    """The loop's health since the previous report, for /diagnostics (plain data: it crosses processes)."""

    mode: str
    reason: str
    mode_changes: int
    latch: str
    loop: LoopReport
    values: dict[str, str]
    drives: tuple[DriveReport, ...]


class ControlLoop:
    """Buses, drives, supervisor and stack from hybrid_controller's parameters (see the module's docstring).
    Methods are the node's lifecycle and services; each takes the loop's lock."""

    def __init__(self, params: Mapping[str, Any], emit: Emit = lambda *_event: None, torque_batch: int = 1) -> None:
        p, self._emit, self._torque_batch = dict(params), emit, torque_batch
        robot = load_robot_config(p["robot_config"])
        layout = load_drive_layout(p["drives_config"], robot.actuator_names)
        for warning in check_bus_load(layout, p["control_rate"]):
            emit("log", "warning", warning)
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
            emit("log", "warning", f"{problem}: the sampled sliding mode will chatter")
        self.params, self.dt = p, self.stack.dt
        self.channels = {"wheels": p["wheel_bus_channel"], "arm": p["arm_bus_channel"]}
        self._bitrate = layout.bitrate
        self._buses: dict[str, can.BusABC] = {}
        self._listener: BusListener | None = None
        self._watchdog: PeriodicThread | None = None
        self.drives = DriveSet(layout, robot, self.channels, lambda bus, frames: send_frames(self._buses[bus], frames),
                               feedback_period=self.dt)
        self.supervisor = Supervisor(self.stack, self.drives, settings, self._log, self._mode_changed)
        self.lock = threading.RLock()
        self._new_sample = False
        self._streaming = False
        self._torques: list[tuple[float, list[float]]] = []
        self.callback_errors = 0                 # exceptions caught in the receive thread (a bug if not 0)
        self._cycle_times: list[float] = []
        self._monitor = LoopMonitor(p["control_rate"])
        self._last_cycle = time.monotonic()
        self._logged: dict[str, float] = {}
        self._mode_changes = 0

    def _log(self, level: str, message: str) -> None:
        self._emit("log", level, message)

    def _log_throttled(self, key: str, message: str) -> None:
        """An error line at most once per LOG_THROTTLE s per ``key`` (a failing cycle would log 250 a second)."""
        now = time.monotonic()
        if now - self._logged.get(key, -LOG_THROTTLE) >= LOG_THROTTLE:
            self._logged[key] = now
            self._log("error", message)

    def _mode_changed(self) -> None:
        self._mode_changes += 1
        self._emit("mode", self.supervisor.mode, self.supervisor.reason, self._mode_changes)

    def use_realtime_priority(self) -> None:
        """This process's threads to the node's ``realtime_priority`` (when it runs in a process of its own)."""
        if self.params.get("realtime_priority"):
            in_effect, what = use_fifo(self.params["realtime_priority"])
            self._log("info" if in_effect else "warning", f"control process scheduling: {what}")

    @property
    def mode(self) -> str:
        return self.supervisor.mode

    @property
    def reason(self) -> str:
        return self.supervisor.reason

    # -- lifecycle -------------------------------------------------------------------------------------------
    def configure(self) -> None:
        """Open the buses and follow the feedback; the drives stay idle."""
        self._buses = open_buses(self.params["can_interface"], self.channels, self._bitrate,
                                 message_ids=FEEDBACK_IDS)
        self._listener = listen(self._buses, self._on_frame, self._receive_failed, self._on_batch)
        self._watchdog = PeriodicThread(1.0 / self.params["watchdog_rate"], self._on_watchdog, self._watchdog_failed,
                                        "control watchdog")
        self._watchdog.start()

    def activate(self) -> str:
        """Clear the drives' errors; arm after ``rearm_periods`` of trusted inputs. What was latched before."""
        with self.lock:
            return self.supervisor.activate(time.time())

    def deactivate(self) -> None:
        """Brake now and return once every drive is IDLE (the stop runs on feedback-driven cycles, or on the
        watchdog's when the feedback stops); what is still armed after SHUTDOWN_STOP_LIMIT goes IDLE then."""
        if not self._buses:
            return
        with self.lock:
            self.supervisor.deactivate(time.time())
        deadline = time.monotonic() + SHUTDOWN_STOP_LIMIT
        while self.supervisor.stopping and time.monotonic() < deadline:
            time.sleep(self.dt)
            if time.monotonic() - self._last_cycle > 1.5 * self.dt:    # the feedback stopped: step it here
                self._cycle()
        with self.lock:
            self.supervisor.disarm_all()

    def cleanup(self) -> None:
        """Stop before the buses close: the arm on its brakes, the wheels ramped to rest by their own loop, IDLE."""
        self._stop_threads()
        if not self._buses:
            return
        with self.lock:
            start = time.monotonic()
            self.supervisor.begin_shutdown_stop(time.time())
            while self.supervisor.stopping and time.monotonic() - start < SHUTDOWN_STOP_LIMIT:
                time.sleep(self.dt)
                self.supervisor.continue_shutdown_stop(time.time())
            self.supervisor.disarm_all(every=True)
            for bus in self._buses.values():
                bus.shutdown()
            self._buses = {}

    def close(self) -> None:
        """The node is gone (its process ended, or it closed this one): stop the motors and close the buses."""
        self.cleanup()

    def _stop_threads(self) -> None:
        if self._listener is not None:
            self._listener.stop()
            self._listener = None
        if self._watchdog is not None:
            self._watchdog.stop()
            self._watchdog = None

    # -- inputs ----------------------------------------------------------------------------------------------
    def set_reference(self, reference: TimedReference) -> None:
        with self.lock:
            self.supervisor.set_reference(reference)

    def retune(self, changes: Mapping[str, Any]) -> None:
        """New gains, checked with the rest as a whole (``ValueError`` refuses), applied between two cycles and
        in place: the law keeps its state, a PID its integral's torque."""
        p = {**self.params, **changes}
        with self.lock:
            self.stack.retune(ControllerSettings.from_parameters(p), np.array(p["hold.kp"]), np.array(p["hold.kd"]),
                              armed=self.mode in ARMED_MODES)
            self.params = p

    def estop(self) -> list[str]:
        """ODrive's Estop to every drive, brake latched; the drives that could not be told."""
        with self.lock:
            return self.supervisor.estop(time.time())

    def clear_estop(self) -> str:
        with self.lock:
            return self.supervisor.clear_estop(time.time())

    def stream_torques(self, on: bool) -> None:
        with self.lock:
            self._streaming, self._torques = on, []

    def _on_frame(self, bus: str, msg: can.Message) -> None:
        """Receive thread: decode feedback (the cycle runs once the wake-up's frames are all taken)."""
        with self.lock:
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
            self._log_throttled("cycle", f"control cycle failed: {exc!r}")

    def _receive_failed(self, exc: Exception) -> None:
        self._log_throttled("receive", f"CAN receive failed: {exc!r}")

    # -- the cycle -------------------------------------------------------------------------------------------
    def _on_watchdog(self) -> None:
        """No feedback-driven cycle for 1.5 control periods: run one, which finds the state stale and acts. And
        the process's own demotion from SCHED_FIFO (a runaway thread), said while it lasts."""
        if self._buses and time.monotonic() - self._last_cycle > 1.5 * self.dt:
            self._cycle()
        if demotion():
            self._log_throttled("scheduling", f"control process scheduling: {demotion()}")

    def _watchdog_failed(self, exc: Exception) -> None:
        self.callback_errors += 1
        self._log_throttled("watchdog", f"watchdog cycle failed: {exc!r}")

    def _cycle(self) -> None:
        with self.lock:
            start, self._last_cycle, self._new_sample = time.perf_counter(), time.monotonic(), False
            self._monitor.tick(self._last_cycle)
            now = time.time()
            torque = self.supervisor.cycle(now)
            if self._streaming:
                self._torques.append((now, torque.tolist()))
                if len(self._torques) >= self._torque_batch or now - self._torques[0][0] >= TORQUE_BATCH_AGE:
                    self._emit("torques", self._torques)
                    self._torques = []
            self._cycle_times.append(time.perf_counter() - start)

    # -- reports ---------------------------------------------------------------------------------------------
    def report(self) -> ControlReport:
        """Health since the previous report (and the reference limiter's largest excess, reset here)."""
        with self.lock:
            times, self._cycle_times = np.array(self._cycle_times[-500:]) * 1e3, []
            s, c = self.supervisor, self.supervisor.counters
            values = {
                "saturated": c.saturated, "callback_errors": self.callback_errors,
                "drive_faults": ";".join(s.faults.values()), "reference_limited_periods": c.limited_periods,
                "reference_largest_excess": f"{c.largest_excess:.4f}", "late_samples": s.timing.late_samples,
                "dropped_samples": s.timing.dropped_samples,
                "send_errors": " ".join(f"{k}={v}" for k, v in sorted(self.drives.send_errors.items())),
                "cycle_ms_median": f"{np.median(times):.3f}" if times.size else "nan",
                "cycle_ms_max": f"{times.max():.3f}" if times.size else "nan"}
            c.largest_excess = 0.0
            drives = tuple(self._drive_report(*status) for status in self.drives.drive_status())
            return ControlReport(s.mode, s.reason, self._mode_changes, s.latch or "", self._monitor.report(),
                                 {k: str(v) for k, v in values.items()}, drives)

    def _drive_report(self, drive, state: int, error: int, heartbeat: float) -> DriveReport:
        """error with its fault; stale when its heartbeat is older than the arming grace (or never came); warn
        when idle while its bus is armed; else ok."""
        armed, age = self.drives.armed[drive.bus], time.time() - heartbeat
        if fault := self.supervisor.faults.get(drive.joint):
            level, message = "error", fault
        elif not age <= self.drives.arming_grace:
            level, message = "stale", "no heartbeat" + (f" for {age:.2f} s" if age == age else " yet")
        elif armed and state != AxisState.CLOSED_LOOP_CONTROL:
            level, message = "warn", f"axis state {state} while armed (arming)"
        else:
            level, message = "ok", "ok"
        return DriveReport(drive.joint, f"{self.channels[drive.bus]}:{drive.node_id}", level, message, state, error,
                           armed)



class IsolatedControlLoop:
    """A ``ControlLoop`` in a process of its own (``control.isolated``), with the same methods. ``on_event(kind,
    *args)`` gets its events on a reader thread; ``on_exit(description)`` if that process ends unasked."""

    CALL_TIMEOUT = 0.5
    """s a call waits for its answer (a cycle takes well under 1 ms; only deactivate and cleanup, which wait for
    the stop, wait longer): the node's single executor must stay responsive."""
    KILL_AFTER = 2.0
    """s a control process may leave a call unanswered, hearing nothing from it since, before the node kills it
    (a hung or stopped loop: the drives' watchdog and platform_guard then stop the motors, and the node
    reports the fault)."""

    def __init__(self, params: Mapping[str, Any], on_event: Callable[..., None],
                 on_exit: Callable[[str], None]) -> None:
        self.mode, self.reason = "brake", "starting"
        self._changes = -1                       # the mode's sequence number (reports and events may cross)
        self._mode_lock = threading.Lock()
        self._on_event = on_event
        self.process = IsolatedObject(self._event, on_exit, kill_after=self.KILL_AFTER)
        try:
            self.process.start(f"{__name__}:ControlLoop", dict(params), torque_batch=TORQUE_BATCH)
            self.process.call("use_realtime_priority")
            report = self.process.call("report")
        except BaseException:
            self.process.close(self.CALL_TIMEOUT)
            raise
        self.mode, self.reason = report.mode, report.reason

    def _adopt(self, report: ControlReport) -> None:
        self._set_mode(report.mode, report.reason, report.mode_changes)

    def _set_mode(self, mode: str, reason: str, changes: int) -> None:
        with self._mode_lock:
            if changes >= self._changes:
                self.mode, self.reason, self._changes = mode, reason, changes

    def gone(self, reason: str) -> None:
        """The process ended unasked: a fault, for good."""
        self._set_mode(FAULT, reason, 1 << 62)

    def _event(self, kind: str, args: tuple) -> None:
        if kind == "mode":
            self._set_mode(*args)
        self._on_event(kind, *args)

    def configure(self) -> None:
        self.process.call("configure", timeout=self.CALL_TIMEOUT)

    def activate(self) -> str:
        return self.process.call("activate", timeout=self.CALL_TIMEOUT)

    def deactivate(self) -> None:
        """Brake and return once every drive is IDLE; nothing to do once the process is gone (so the node can
        leave active and report the fault)."""
        if not self.process.ended:
            self.process.call("deactivate", timeout=SHUTDOWN_STOP_LIMIT + self.CALL_TIMEOUT)

    def cleanup(self) -> None:
        if not self.process.ended:
            self.process.call("cleanup", timeout=SHUTDOWN_STOP_LIMIT + self.CALL_TIMEOUT)

    def set_reference(self, reference: TimedReference) -> None:
        self.process.cast("set_reference", reference)

    def retune(self, changes: Mapping[str, Any]) -> None:
        self.process.call("retune", dict(changes), timeout=self.CALL_TIMEOUT)

    def estop(self) -> list[str]:
        return self.process.call("estop", timeout=self.CALL_TIMEOUT)

    def clear_estop(self) -> str:
        return self.process.call("clear_estop", timeout=self.CALL_TIMEOUT)

    def stream_torques(self, on: bool) -> None:
        self.process.cast("stream_torques", on)

    def report(self) -> ControlReport:
        """The loop's report, with what the two ends dropped (events, casts); the mode is taken from it too (a
        mode event the node did not read in time is not lost for longer than a report)."""
        report = self.process.call("report", timeout=self.CALL_TIMEOUT)
        self._adopt(report)
        events = self.process.dropped(self.CALL_TIMEOUT)
        dropped = {"events_dropped": str(events), "casts_dropped": str(self.process.casts_dropped)}
        return replace(report, values={**report.values, **dropped})

    def close(self) -> None:
        """End the process: it stops the motors and closes its buses first (``ControlLoop.close``)."""
        self.process.close(SHUTDOWN_STOP_LIMIT + self.CALL_TIMEOUT)
