"""What the motors get each control period, decided without ROS: the controller's modes as a state machine fed
with explicit times (docs/safety.md).

Modes, and what the motors get in each (every change starts from the measured state):

* ``active``: the stack tracks the reference (``ControlStack.track``), brought from the instant it is for to
  each bus's sample instant at its own velocity and acceleration.
* ``hold`` (state fresh; the reference missing or stale with ``safe_mode: hold``, or a late sample): gravity
  plus a PD to a constant-deceleration stop from the state at entry, plus what the law's integral held.
* ``brake`` (state stale, inactive, a refused input, or ``safe_mode: brake``): the arm IDLE on its brakes (or
  stopped under torque first when its state is fresh), the wheels ramped to rest by their own velocity loop.
* ``fault`` (a drive's error, a drive that left closed loop, a jumped encoder, failed sends): as brake, latched
  until ``activate``.

Stall-proof timing: the law runs once per cycle on the newest arm sample only (a backlog after a stall is
dropped and counted), with ``dt`` the time between the samples it ran on (bounded). A sample that comes more
than ``max_sample_gap`` after the previous one, or is older than that when the cycle runs, means the loop
stalled: the supervisor holds, and returns to tracking only after ``resume_periods`` on-time samples, from the
measured state (the reference limiter restarts there).

Every time is seconds on one clock, the one the feedback is stamped with. Not thread-safe: the node serialises
its calls.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mobmanip_ros.control.braking import BrakeStop
from mobmanip_ros.control.settling import StartupSettle
from mobmanip_ros.control.stack import ControlStack
from mobmanip_ros.control.timing import REARM_GAP_FACTOR, ArmingDebounce, SampleTiming
from mobmanip_ros.core.controllers import ActuatorReference, ActuatorState, saturate
from mobmanip_ros.core.stopping import StoppingTrajectory
from mobmanip_ros.hardware.drive_set import DriveSet

BRAKE, HOLD, ACTIVE, FAULT = "brake", "hold", "active", "fault"
ARMED_MODES = (HOLD, ACTIVE)
SAFE_MODES = (HOLD, BRAKE)
ARMING = "arming"
INACTIVE_REASON = "inactive: activate the node (lifecycle) to arm the drives"
ESTOP_REASON = ("emergency stop (~/estop): every drive disarmed by Estop; ~/clear_estop, then activate the node, "
                "re-arms")

Log = Callable[[str, str], None]
"""(level: info | warning | error, message)."""


@dataclass(frozen=True)
class SupervisorSettings:
    """The supervisor's parameters (hybrid_controller's of the same names; s and rad unless said)."""

    rate: float = 250.0                  # Hz
    max_state_age: float = 0.05
    max_reference_age: float = 0.05
    safe_mode: str = HOLD
    rearm_periods: int = 25
    max_failed_send_periods: int = 5
    max_sample_gap: float = 0.02         # beyond it between two samples (or a sample's age), the loop stalled
    resume_periods: int = 5              # on-time samples after a stall before tracking resumes
    settle_tolerance: float = 0.0001     # after a fresh arming, tracking starts with the arm this close ...
    settle_timeout: float = 3.0          # ... or after this long (0: no settling)

    def __post_init__(self) -> None:
        if self.safe_mode not in SAFE_MODES:
            raise ValueError(f"safe_mode must be hold or brake, got {self.safe_mode!r}")
        if not 1.0 / self.rate <= self.max_sample_gap < self.max_state_age:
            raise ValueError(f"max_sample_gap {self.max_sample_gap} s must be at least a period and below "
                             f"max_state_age ({self.max_state_age} s)")

    @classmethod
    def from_parameters(cls, p: Mapping[str, Any]) -> SupervisorSettings:
        keys = {f.name: "control_rate" if f.name == "rate" else f.name for f in fields(cls)}
        return cls(**{name: p[key] for name, key in keys.items() if key in p})


@dataclass(frozen=True)
class TimedReference:
    """A reference with its times on the supervisor's clock."""

    reference: ActuatorReference
    stamp: float        # when the planner sent it
    arrival: float      # when it came
    instant: float      # the instant it is for (stamp + time_from_start)


@dataclass
class Counters:
    """What the law did since start (the node reports them on /diagnostics with ``SampleTiming``'s)."""

    saturated: int = 0              # actuator-periods clipped to the effort limit
    limited_periods: int = 0        # periods the reference limiter held the reference back
    largest_excess: float = 0.0     # rad, since the last report


class Supervisor:
    """The controller's mode logic over ``stack`` and ``drives``; ``on_change()`` is called on every mode change."""

    def __init__(self, stack: ControlStack, drives: DriveSet, settings: SupervisorSettings, log: Log,
                 on_change: Callable[[], None] = lambda: None) -> None:
        self.stack, self.drives, self.settings, self._log, self._on_change = stack, drives, settings, log, on_change
        self.period = 1.0 / settings.rate
        self.mode, self.reason = BRAKE, "waiting for state and reference"
        self.latch: str | None = INACTIVE_REASON      # why brake is latched (None: may arm)
        self.faults: dict[str, str] = {}
        self.counters = Counters()
        self.timing = SampleTiming(self.period, settings.max_sample_gap, settings.resume_periods)
        self._debounce = ArmingDebounce(settings.rearm_periods, REARM_GAP_FACTOR * settings.max_state_age)
        self._settle = StartupSettle(settings.settle_tolerance, settings.settle_timeout)
        self._brake = BrakeStop(stack, drives, self.period)
        self._refusal = ""
        self._reference: TimedReference | None = None
        self._sent = np.zeros(10)                     # the law's last torque since the drives armed (else 0)
        self._failed_send_periods = 0
        self._hold: StoppingTrajectory | None = None  # the hold's stop from the state at its entry
        self._hold_started = 0.0
        self._last_state = (np.zeros(10), np.zeros(10))

    # -- inputs --------------------------------------------------------------------------------------------------
    def set_reference(self, reference: TimedReference) -> None:
        self._reference = reference

    def _reference_fresh(self, now: float) -> bool:
        """Fresh by its stamp and by its arrival, neither in the future beyond the age limit."""
        r, age = self._reference, self.settings.max_reference_age
        return r is not None and abs(now - r.stamp) <= age and abs(now - r.arrival) <= age

    # -- the cycle -----------------------------------------------------------------------------------------------
    def cycle(self, now: float) -> np.ndarray:
        """One period at ``now``; returns the joint torques sent (zeros when none)."""
        state = self.drives.state(now, self.settings.max_state_age)
        if state is not None:
            self._last_state = state[0], state[1]
        self._latch_drive_faults()
        sample = self.drives.samples["arm"]
        new_sample = sample is not None and self.timing.is_new(sample.stamp)
        dt = (self.timing.take(sample.stamp, self.drives.completed["arm"], now, self.stack.longest_dt)
              if new_sample else self.period)
        new_sample = new_sample and state is not None     # the law runs on it only with the wheels' fresh too
        reference_fresh = self._reference_fresh(now)
        if new_sample:
            self._settled(state[0], now, reference_fresh)
        mode, reason = self._wanted_mode(state is not None, reference_fresh)
        changed = mode != self.mode
        self._enter(mode, reason, now, state)
        if mode == BRAKE:
            self._refusal = ""
        if mode in ARMED_MODES:
            if not (new_sample or changed):
                # Between samples (a watchdog cycle) the last command is repeated, what the drives apply anyway:
                # their watchdogs stay fed until the state is too old to trust.
                self.drives.send_torques(self._sent)
                return self._sent
            return self._armed_torque(state, dt)
        if not changed:
            return self._brake.step(now, state)
        return np.zeros(10)

    def _latch_drive_faults(self) -> None:
        """The drives' faults and failed sends, latched: a reason stays until activate."""
        self._failed_send_periods = self._failed_send_periods + 1 if self.drives.take_failed_send() else 0
        for joint, reason in self.drives.faults().items():
            if reason not in self.faults.get(joint, ""):
                self.faults[joint] = f"{self.faults[joint]}; {reason}" if joint in self.faults else reason
        if self._failed_send_periods >= self.settings.max_failed_send_periods:
            self.faults["can"] = f"{self._failed_send_periods} periods of failed sends: {self.drives.last_send_error}"

    def _settled(self, position: np.ndarray, now: float, reference_fresh: bool) -> None:
        """The start-up settling's progress on a new sample; the end is logged."""
        outcome = self._settle.update(position, now, reference_fresh)
        if outcome == "timed out":
            self._log("warning", f"settling timed out after {self.settings.settle_timeout:g} s with the arm "
                                 f"{self._settle.error * 1e3:.2f} mrad from its armed pose: tracking from here")
        elif outcome:
            self._log("info", f"settled: the arm within {self._settle.error * 1e3:.2f} mrad of its armed pose")

    def _wanted_mode(self, state_fresh: bool, reference_fresh: bool) -> tuple[str, str]:
        mode, reason = self._safe_mode(state_fresh, reference_fresh)
        if mode == ACTIVE and self.timing.stalled:
            mode, reason = self.settings.safe_mode, (f"late: {self.timing.late_by * 1e3:.1f} ms without a sample "
                                                     f"(the loop stalled); tracking resumes after "
                                                     f"{self.settings.resume_periods} on-time samples")
        if mode not in ARMED_MODES:
            self._debounce.restart()
        elif self.mode not in ARMED_MODES:
            if not self._debounce.sample(self.drives.samples["arm"].stamp):
                return self.mode, (f"{ARMING}: inputs trusted for {self._debounce.count} of "
                                   f"{self._debounce.needed} periods")
            self._settle.begin(self._last_state[0], self.drives.samples["arm"].stamp)
        if mode in ARMED_MODES and self._settle.target is not None:
            mode, reason = HOLD, self._settle.reason()
        return mode, reason

    def _safe_mode(self, state_fresh: bool, reference_fresh: bool) -> tuple[str, str]:
        if self.latch == ESTOP_REASON:     # the drives' ESTOP_REQUESTED errors are its effect, not a new fault
            return BRAKE, self.latch
        if self.faults:
            return FAULT, "; ".join(self.faults.values()) + "; activate the node to clear and re-arm"
        if self.latch:
            return BRAKE, self.latch
        if self._refusal:
            return BRAKE, self._refusal
        if not state_fresh:
            return BRAKE, "measured state missing or stale"
        if not reference_fresh:
            return self.settings.safe_mode, "reference missing or stale"
        return ACTIVE, "tracking"

    def _armed_torque(self, state: tuple[np.ndarray, np.ndarray, np.ndarray], dt: float) -> np.ndarray:
        """The period's torque in hold or active, sent; brakes instead (from the next period) if it is unusable."""
        position, velocity, stamps = state
        try:
            if self.mode == ACTIVE or self._settle.target is not None:
                torque, clipped = self._tracked(ActuatorState(position, velocity), stamps, dt)
            else:
                target = self._hold.sample(stamps[-1] - self._hold_started)
                torque, clipped = saturate(self.stack.hold_torque(position, velocity, target), self.stack.effort_limits)
        except ValueError as exc:
            return self._refuse(f"controller refused its input: {exc}")
        if not np.isfinite(torque).all():
            return self._refuse("non-finite torque")
        self.counters.saturated += clipped
        self.drives.send_torques(torque)
        self._sent = torque
        return torque

    def _tracked(self, state: ActuatorState, stamps: np.ndarray, dt: float) -> tuple[np.ndarray, int]:
        """The law's torque on the reference (brought to each bus's sample instant), or, while settling, on the
        armed pose at rest."""
        if self._settle.target is not None:
            rest = np.zeros(10)
            wanted = ActuatorReference(self._settle.target, rest, rest)
        else:
            r, bound = self._reference, self.settings.max_reference_age
            wanted = r.reference.shifted(np.clip(stamps - r.instant, -bound, bound))
        out = self.stack.track(state, wanted, dt)
        if out.reference.limited:
            self.counters.limited_periods += 1
            self.counters.largest_excess = max(self.counters.largest_excess, out.reference.excess)
        return out.torque, out.saturated

    def _refuse(self, reason: str) -> np.ndarray:
        """The last torque again now (bumpless: zero would drop the arm's gravity for a period), brake from the
        next period, re-arm after the debounce as after stale data."""
        self._refusal = reason
        self.drives.send_torques(self._sent)
        return self._sent

    # -- modes ---------------------------------------------------------------------------------------------------
    def _enter(self, mode: str, reason: str, now: float, state: tuple | None) -> None:
        """Change mode, starting the new one from the measured state (one transition per period at most)."""
        if mode != self.mode or (reason != self.reason and not reason.startswith(("arming", "settling"))):
            self._log("info" if mode == ACTIVE else "warning", f"{mode}: {reason}")
        previous, self.mode, self.reason = self.mode, mode, reason
        if mode == previous:
            return
        position, velocity = self._last_state
        if mode in ARMED_MODES:
            self._arm(previous, now, state)
        elif previous in ARMED_MODES:
            self._settle.end()
            self._sent = np.zeros(10)             # a torque of this stretch only: none is resent after re-arming
            self._brake.start(now, position, velocity, arm_controlled=mode == BRAKE and state is not None)
        elif mode == FAULT and self.drives.armed["arm"]:
            self.drives.disarm("arm")             # a fault during a controlled stop ends it on the brakes
        self._on_change()

    def _arm(self, previous: str, now: float, state: tuple | None) -> None:
        """Hold or active from ``previous``: a new arming starts the law afresh; hold <-> active keeps it."""
        position, velocity = self._last_state
        fresh = previous not in ARMED_MODES
        for bus in self.drives.armed:
            if fresh or not self.drives.armed[bus]:
                self.drives.arm(bus, now)
        if fresh:
            self.timing.forgive()
            self._brake.cancel()
        self.stack.start_tracking(position, velocity, fresh)
        self._hold = None if self.mode == ACTIVE else self.stack.stop_from(position, velocity)
        self._hold_started = state[2][-1] if state is not None else now

    # -- lifecycle and emergency stop ----------------------------------------------------------------------------
    def activate(self, now: float) -> str:
        """Clear every drive's errors, then arm on trusted inputs (``rearm_periods``); returns what was latched.
        ``ValueError`` while an emergency stop is latched (here or in a drive's heartbeat) or if Clear_Errors
        cannot be sent."""
        estopped = self.drives.estopped()
        if self.latch == ESTOP_REASON or estopped:
            raise ValueError("emergency stop latched" + (f" in {', '.join(estopped)}" if estopped else "")
                             + ": call ~/clear_estop first")
        was = "; ".join(v for v in (self.latch, *self.faults.values()) if v and v != INACTIVE_REASON)
        self.disarm_all()                      # arming starts from idle drives, whatever a fault left armed
        failed = self.drives.clear_errors(now)
        if failed:
            raise ValueError(f"Clear_Errors not sent ({failed}); the drives stay idle")
        self.latch, self.faults, self._failed_send_periods = None, {}, 0
        self._debounce.restart()
        self._enter(BRAKE, "activated: arming on trusted inputs", now, None)
        return was

    def deactivate(self, now: float) -> None:
        """Brake now (latched until activate); ``stopping`` says while the stop still runs."""
        if self.latch != ESTOP_REASON:          # deactivating does not hide an emergency stop
            self.latch = INACTIVE_REASON
        self.cycle(now)

    @property
    def stopping(self) -> bool:
        """A stop is still bringing armed drives to rest."""
        return self._brake.running

    def begin_shutdown_stop(self, now: float) -> None:
        """Before the buses close: the arm on its brakes, the wheels ramped to rest by their own loop. A stop
        already running goes on (started again it would ramp from the speed measured before it began)."""
        if self.drives.armed["wheels"] and not self._brake.running:
            position, velocity = self._last_state
            self._brake.start(now, position, velocity, arm_controlled=False)

    def continue_shutdown_stop(self, now: float) -> None:
        self._brake.step(now, None)

    def disarm_all(self, every: bool = False) -> None:
        """Whatever is still armed goes IDLE now (``every``: every drive, armed or not, as before a bus closes)."""
        for bus, armed in self.drives.armed.items():
            if armed or every:
                self.drives.disarm(bus)
        self._brake.cancel()

    def estop(self, now: float) -> list[str]:
        """ODrive's Estop frame to every drive, brake latched; the reasons of the sends that failed (those
        drives stay armed, so the brake's frames still go to them)."""
        failed = self.drives.estop()
        if not failed:
            self._brake.cancel()
        self.latch = ESTOP_REASON
        self.cycle(now)
        return failed

    def clear_estop(self, now: float) -> str:
        """The explicit reset of an emergency stop (the caller checks the node is inactive); the failed send's
        reason, or ''. The drives stay idle until activate."""
        failed = self.drives.clear_estop(now)
        if not failed and self.latch == ESTOP_REASON:
            self.latch = INACTIVE_REASON
        self.cycle(now)
        return failed
