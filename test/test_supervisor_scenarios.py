"""The controller's supervisor in simulated time: no ROS graph, no sleeps (issue 20).

The deployed stack (config/hybrid_controller.yaml, built by ``control.stack`` as the node builds it), the
``Supervisor`` and the ``DriveSet`` run against the fake robot's own drive emulators and plant
(``sim.fake_drives``) on a simulated clock. Each scenario is judged against an independent reference: the same
run without the event. In the first 10 periods after the event, every arm joint's applied torque stays within
25 N m of that run's (the gravity difference of the two poses added), and the TCP and the platform stay within
their speed limits (0.25 and 0.4 m/s: ISO 10218's reduced speed, robot.yaml's platform limit) or the reference
run's speed, whichever is higher.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import can
import numpy as np
import pytest

from mobmanip_ros.control.platform_guard import STOPPED, PlatformGuard
from mobmanip_ros.control.stack import StackOptions, stack_from_parameters
from mobmanip_ros.control.supervisor import (
    ACTIVE,
    ARMED_MODES,
    BRAKE,
    FAULT,
    HOLD,
    SupervisorSettings,
    TimedReference,
)
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.models import nominal_arm
from mobmanip_ros.hardware.protocol import AXIS_ERROR_WATCHDOG_TIMER_EXPIRED, AxisState
from mobmanip_ros.ros.controller_parameters import SPECS as CONTROLLER_SPECS
from mobmanip_ros.ros.graph import deployed_parameters
from mobmanip_ros.sim.supervised_loop import SupervisedRobot

RATE = 250.0
DT = 1.0 / RATE
EVENT = 1.5
"""s: every event starts here, mid-motion."""
MARGIN = 25.0
"""N m: the bound on an arm joint's torque change over the first 10 periods after an event."""
TCP_SPEED_LIMIT, PLATFORM_SPEED_LIMIT = 0.25, 0.4
POSES = {"home": None, "reach": np.array([0.3, -1.2, 1.4, -1.6, -1.57, 0.4])}
ARM_MOVE = np.array([0.35, -0.25, 0.3, 0.25, 0.2, 0.3])
"""rad over MOVE_TIME: the arm's part of the scenario's motion."""
WHEEL_MOVE = 6.0
"""rad of every wheel over MOVE_TIME: 0.25 m forward, at most 0.19 m/s."""
MOVE_TIME = 2.6
MOVE_START = 1.0
"""s: the move begins here, or once the supervisor tracks if that is later (start-up settling)."""
CRUISE = 0.4 / 0.0825
"""rad/s of every wheel: the platform at 0.4 m/s (robot.yaml's wheel radius)."""
GUARD_SILENCE = 0.06
"""s: platform_guard's default."""


def controller_parameters() -> dict:
    return deployed_parameters("hybrid_controller", CONTROLLER_SPECS)


def move(start: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scenario's reference at ``t``: a cosine move of the arm and the wheels from ``start`` (10)."""
    delta = np.concatenate([np.full(4, WHEEL_MOVE), ARM_MOVE])
    s, w = min(max(t / MOVE_TIME, 0.0), 1.0), np.pi / MOVE_TIME
    moving = float(s < 1.0)
    return (start + delta * 0.5 * (1 - np.cos(np.pi * s)), delta * 0.5 * w * np.sin(np.pi * s) * moving,
            delta * 0.5 * w * w * np.cos(np.pi * s) * moving)


@dataclass
class Trace:
    time: list[float] = field(default_factory=list)
    torque: list[np.ndarray] = field(default_factory=list)      # applied by the drives over the period before
    q: list[np.ndarray] = field(default_factory=list)
    tcp: list[np.ndarray] = field(default_factory=list)
    base: list[np.ndarray] = field(default_factory=list)
    mode: list[str] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(v) for k, v in vars(self).items()}


class Rig(SupervisedRobot):
    """Plant, drives and controller on one simulated clock (``sim.supervised_loop``), with the scenario's reference
    and its fault injection. ``one_by_one`` runs a cycle per completed arm sample of a backlog (how the node's
    receive thread ran before the fix), else one per delivery, on the newest."""

    def __init__(self, robot, layout, posture: np.ndarray | None, settings: SupervisorSettings | None = None,
                 one_by_one: bool = False, profile=move, guard: bool = False, reseed: bool = False) -> None:
        self.failures: dict[str, Exception] = {}
        self.guard = PlatformGuard(layout.on_bus("wheels"), GUARD_SILENCE, 12.0) if guard else None
        super().__init__(robot, layout, controller_parameters(), posture, settings or SupervisorSettings())
        self.one_by_one, self.profile, self.reseed = one_by_one, profile, reseed
        self.start = np.concatenate([np.zeros(4), self.fake.plant.state.q])
        self.trace = Trace()
        self.move_start = float("inf")

    def _send(self, bus: str, frames: list[tuple[int, bytes]]) -> None:
        if bus in self.failures:
            raise self.failures[bus]
        self.fake.send(bus, frames)
        if self.guard is not None and bus == "wheels":
            for can_id, data in frames:
                self.guard.ingest(can_id, data, self.t)

    def period(self, controller_runs: bool = True, feedback: bool = True, reference: bool = True,
               moving: bool = True) -> None:
        """One control period: the plant and drives advance, their feedback goes out, and (unless stalled) the
        controller takes what waits, with the planner's newest reference."""
        torque = self.advance(feedback)
        if self.guard is not None:
            self._guard_period()
        if self.reseed and self.supervisor.mode != ACTIVE:     # as the planner does until the law tracks
            plant = self.fake.plant.state
            self.start = np.concatenate([plant.wheel_angle, plant.q])
        if controller_runs:
            if self.move_start == float("inf") and self.supervisor.mode == ACTIVE:
                self.move_start = max(MOVE_START, self.t)
            if reference:
                t = self.t - self.move_start if moving else 0.0
                self.supervisor.set_reference(TimedReference(ActuatorReference(*self.profile(self.start, max(t, 0.0))),
                                                             self.t, self.t, self.t + DT))
            for bus, can_id, data, stamp in self.waiting:
                if self.drives.ingest(bus, can_id, data, stamp) and self.one_by_one and bus == "arm":
                    self.supervisor.cycle(self.t)
            if not self.one_by_one or not self.waiting:
                self.supervisor.cycle(self.t)
            self.waiting = []
        plant = self.fake.plant
        for name, value in (("time", self.t), ("torque", torque), ("q", plant.state.q.copy()),
                            ("tcp", plant.tcp_position()), ("base", plant.state.base_pose.copy()),
                            ("mode", self.supervisor.mode)):
            getattr(self.trace, name).append(value)

    def _guard_period(self) -> None:
        """The guard, another host on the wheel bus: it sees the drives' frames, and the controller its frames."""
        for bus, can_id, data, stamp in self.waiting:
            if bus == "wheels" and stamp == self.t:
                self.guard.ingest(can_id, data, stamp)
        frames = self.guard.tick(self.t)
        self.fake.send("wheels", frames)
        self.waiting += [("wheels", can_id, data, self.t) for can_id, data in frames]

    def run_until(self, t_end: float, **kwargs) -> None:
        while self.t < t_end - 1e-9:
            self.period(**kwargs)


def armed(rig: Rig) -> Rig:
    """The rig tracking (armed and settled), its reference still at the start pose."""
    while rig.supervisor.mode != ACTIVE and rig.t < MOVE_START:
        rig.period()
    assert rig.supervisor.mode == ACTIVE, rig.logs
    return rig


def stalled_run(robot, layout, posture, stall: float, **rig_options) -> dict[str, np.ndarray]:
    rig = armed(Rig(robot, layout, posture, **rig_options))
    rig.run_until(EVENT)
    rig.run_until(EVENT + stall, controller_runs=False)
    rig.run_until(EVENT + stall + 0.5)
    return rig.trace.arrays() | {"rig": rig}


def speeds(trace: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """TCP and platform speed (m/s) per period, by finite differences of the true poses."""
    return (np.linalg.norm(np.diff(trace["tcp"], axis=0), axis=1) / DT,
            np.linalg.norm(np.diff(trace["base"][:, :2], axis=0), axis=1) / DT)


def first_periods_after(trace: dict, t: float, n: int = 10) -> slice:
    start = int(np.searchsorted(trace["time"], t - 1e-9))
    return slice(start, start + n)


def rearm_kick(rig: Rig, after: float) -> float:
    """N m by which the arm's applied torque, over the first 10 periods after the drives re-arm (after
    ``after``), leaves the torque it holds once settled there (at rest at the armed pose: settling ends
    within settle_tolerance of it), beyond MARGIN."""
    trace = rig.trace.arrays()
    later = trace["time"] > after
    armed = int(np.flatnonzero(later & np.isin(trace["mode"], ARMED_MODES))[0])
    settled = int(np.flatnonzero(later & (trace["mode"] == ACTIVE))[0])
    window = slice(armed + 1, armed + 11)              # torque is what the period before applied
    return float((np.abs(trace["torque"][window, 4:] - trace["torque"][settled, 4:]) - MARGIN).max())


def torque_excess(event: dict, nominal: dict, window: slice) -> float:
    """N m by which the arm's applied torque leaves the reference run's, beyond MARGIN plus gravity's change."""
    arm = nominal_arm_cache()
    gravity_change = np.array([np.abs(arm.gravity(a) - arm.gravity(b)) for a, b in
                               zip(event["q"][window], nominal["q"][window], strict=True)])
    deviation = np.abs(event["torque"][window, 4:] - nominal["torque"][window, 4:])
    return float((deviation - gravity_change - MARGIN).max())


_ARM = {}


def nominal_arm_cache():
    return _ARM["arm"]


@pytest.fixture(scope="module", autouse=True)
def _arm_model(robot_config):
    _ARM["arm"] = nominal_arm(robot_config)


@pytest.fixture(scope="module")
def nominal_runs(robot_config, robot_layout) -> dict[str, dict]:
    """Per pose, the scenario without any event."""
    runs = {}
    for name, posture in POSES.items():
        rig = armed(Rig(robot_config, robot_layout, posture))
        rig.run_until(EVENT + 1.5)
        runs[name] = rig.trace.arrays()
    return runs


def assert_within_speed_limits(event: dict, nominal: dict) -> None:
    tcp, base = speeds(event)
    tcp_ref, base_ref = speeds(nominal)
    n = min(tcp.size, tcp_ref.size)
    assert tcp[:n].max() <= max(TCP_SPEED_LIMIT, tcp_ref[:n].max()) + 1e-6, tcp[:n].max()
    assert base[:n].max() <= max(PLATFORM_SPEED_LIMIT, base_ref[:n].max()) + 1e-6, base[:n].max()


def test_the_scenario_moves_the_arm_and_the_platform_within_their_limits(nominal_runs) -> None:
    for run in nominal_runs.values():
        tcp, base = speeds(run)
        assert 0.05 < tcp.max() < TCP_SPEED_LIMIT and 0.05 < base.max() < PLATFORM_SPEED_LIMIT, (tcp.max(), base.max())
        assert set(run["mode"][int(MOVE_START / DT):]) == {ACTIVE}


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("stall", [0.010, 0.030, 0.040, 0.060])
def test_a_stall_shorter_than_the_state_age_is_bumpless(robot_config, robot_layout, nominal_runs, pose, stall) -> None:
    """A stall of the controller (GC, page fault, RT throttling) that the drives' watchdog outlasts: the law acts
    once, on the newest sample, with dt from the samples' instants; after a gap beyond max_sample_gap it holds
    and resumes from the measured state. Before: 64-86 N m kicks at 30-40 ms on the process stack."""
    event = stalled_run(robot_config, robot_layout, POSES[pose], stall)
    window = first_periods_after(event, EVENT + stall)
    assert torque_excess(event, nominal_runs[pose], window) <= 0.0
    assert_within_speed_limits(event, nominal_runs[pose])
    supervisor = event["rig"].supervisor
    assert supervisor.mode == ACTIVE, supervisor.reason                # tracking again within 0.5 s
    late = stall > SupervisorSettings().max_sample_gap
    assert (HOLD in event["mode"][window]) == late
    assert supervisor.timing.late_samples == (1 if late else 0)


def test_the_stall_kick_came_from_running_the_backlog(robot_config, robot_layout, nominal_runs) -> None:
    """The mechanism the fix removes: a cycle per queued sample, as the node's receive thread ran them, and a late
    hold only for samples older than max_state_age allows. The same 60 ms stall then kicks the arm beyond the
    bound (here 27-43 N m on shoulder_lift; the node's own 30-40 ms kicks also had a limiter stepped on the
    wall-clock time between those cycles, which this supervisor no longer has)."""
    old = SupervisorSettings(max_sample_gap=0.049)
    event = stalled_run(robot_config, robot_layout, POSES["home"], 0.060, settings=old, one_by_one=True)
    window = first_periods_after(event, EVENT + 0.060)
    assert torque_excess(event, nominal_runs["home"], window) > 0.0


@pytest.mark.parametrize("pose", POSES)
@pytest.mark.parametrize("stall", [0.100, 0.300, 1.0])
def test_a_stall_the_drives_watchdog_outlasts_ends_in_a_latched_fault(robot_config, robot_layout, pose,
                                                                      stall) -> None:
    """The drives' watchdog (100 ms) idles every axis with WATCHDOG_TIMER_EXPIRED: once the controller runs again
    it sees the errors, latches a fault and commands nothing more; the arm is on its brakes."""
    event = stalled_run(robot_config, robot_layout, POSES[pose], stall)
    rig = event["rig"]
    assert rig.supervisor.mode == FAULT
    assert all(a.error & AXIS_ERROR_WATCHDOG_TIMER_EXPIRED for a in rig.fake.axes)
    assert not any(rig.fake.armed()) and not any(rig.drives.armed.values())
    assert "axis error" in rig.supervisor.reason


@pytest.mark.parametrize("pose", POSES)
def test_feedback_cut_brakes_and_restored_feedback_rearms_after_the_debounce(robot_config, robot_layout, pose) -> None:
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    rig.run_until(EVENT + 0.08, feedback=False)
    assert rig.supervisor.mode == BRAKE and "stale" in rig.supervisor.reason
    assert not rig.drives.armed["arm"]                    # on its brakes at once: its state is not fresh
    rig.run_until(EVENT + 0.08 + 1.5)                  # re-armed, settled, tracking
    assert rig.supervisor.mode == ACTIVE
    trace = rig.trace.arrays()
    rearmed = int(np.argmax((trace["time"] > EVENT + 0.08) & (trace["mode"] == ACTIVE)))
    assert trace["time"][rearmed] - (EVENT + 0.08) >= rig.supervisor.settings.rearm_periods * DT - 1e-9
    assert rearm_kick(rig, EVENT + 0.08) <= 0.0


def test_flickering_feedback_does_not_toggle_the_drives(robot_config, robot_layout) -> None:
    """120 ms without feedback, 60 ms with, 17 times: never trusted for rearm_periods in a row, so the drives
    are not armed again until the feedback is steady (each arming is a brake release on the robot)."""
    rig = armed(Rig(robot_config, robot_layout, None))
    rig.run_until(EVENT)
    armings = []
    arm = rig.drives.arm
    rig.drives.arm = lambda bus, now: (armings.append((bus, now)), arm(bus, now))[1]
    for _ in range(17):
        rig.run_until(rig.t + 0.12, feedback=False)
        rig.run_until(rig.t + 0.06)
    assert not armings and rig.supervisor.mode == BRAKE
    flickered = rig.t
    rig.run_until(flickered + 1.0)
    assert rig.supervisor.mode == ACTIVE and {bus for bus, _ in armings} == {"wheels", "arm"}
    assert rearm_kick(rig, flickered) <= 0.0


@pytest.mark.parametrize("error", [can.CanError("bus off"), TypeError("peer's filter 'x'"), OSError(105, "ENOBUFS")],
                         ids=["CanError", "TypeError", "OSError"])
@pytest.mark.parametrize("pose", POSES)
def test_send_failures_of_every_kind_latch_a_fault_and_the_other_bus_still_brakes(robot_config, robot_layout,
                                                                                  error, pose) -> None:
    """Before: only can.CanError was caught; a TypeError out of a peer's bad filters file ended the process."""
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    rig.failures["arm"] = error
    settings = rig.supervisor.settings
    rig.run_until(EVENT + (settings.max_failed_send_periods + 1) * DT)
    assert rig.supervisor.mode == FAULT and type(error).__name__ in rig.supervisor.reason
    assert rig.drives.send_errors[type(error).__name__] >= settings.max_failed_send_periods
    wheels = rig.fake.emulators["wheels"].axes
    assert all(a.control_mode == 2 for a in wheels) or not any(a.powered for a in wheels)   # ramped, or done
    rig.run_until(EVENT + 2.0)
    assert not any(a.powered for a in wheels)
    assert np.abs(rig.fake.plant.state.wheel_rate).max() < 0.05


@pytest.mark.parametrize("pose", POSES)
def test_an_error_in_one_heartbeat_is_not_hidden_by_the_next(robot_config, robot_layout, pose) -> None:
    """A heartbeat carrying an axis error, followed at once by the drive's own clean one (the spoof of the last
    session's flaky test): the error is latched until Clear_Errors."""
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    codec, stamp = rig.drives.codec, rig.t
    node = robot_layout.on_bus("arm")[2].node_id
    for error in (0x800, 0):
        can_id, data = codec.encode_heartbeat(node, error, AxisState.CLOSED_LOOP_CONTROL, 0)
        rig.drives.ingest("arm", can_id, data, stamp)
    rig.period()
    assert rig.supervisor.mode == FAULT and "0x800" in rig.supervisor.reason


@pytest.mark.parametrize("pose", POSES)
def test_a_drive_reboot_is_a_fault(robot_config, robot_layout, pose) -> None:
    """A drive that reboots comes back IDLE with its encoder at zero: its position jumps (re-baselined after five
    consistent frames) and it left closed loop while armed."""
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    axis = rig.fake.emulators["arm"].axes[1]
    axis.disarm()
    rig.fake.encoder_offsets[5] = -rig.fake.plant.state.q[1]
    rig.run_until(EVENT + 0.4)
    assert rig.supervisor.mode == FAULT
    assert "shoulder_lift_joint" in rig.supervisor.reason


@pytest.mark.parametrize("pose", POSES)
def test_a_reference_gap_holds_bumplessly_and_tracking_resumes(robot_config, robot_layout, nominal_runs, pose) -> None:
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    rig.run_until(EVENT + 0.2, reference=False)
    trace = rig.trace.arrays()
    assert HOLD in trace["mode"]
    age = rig.supervisor.settings.max_reference_age
    window = first_periods_after(trace, EVENT + age)
    assert torque_excess(trace, nominal_runs[pose], window) <= 0.0
    rig.run_until(EVENT + 0.5)
    assert rig.supervisor.mode == ACTIVE


@pytest.mark.parametrize("pose", POSES)
def test_a_period_the_law_refuses_stops_bumplessly_and_rearms(robot_config, robot_layout, nominal_runs, pose) -> None:
    """The law refuses its input once mid-motion (its ValueError, e.g. products that overflow): that period gets
    the last torque again (before: zero, the arm's gravity dropped for a period), then the arm stops under
    torque; nothing raises out of the cycle, the mode's reason says why, and the debounce re-arms."""
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    track = rig.stack.track

    def refuse_once(*args):
        rig.stack.track = track
        raise ValueError("injected refusal")
    rig.stack.track = refuse_once
    rig.run_until(EVENT + 2 * DT)
    assert rig.supervisor.mode == BRAKE and "refused its input: injected" in rig.supervisor.reason
    rig.run_until(EVENT + 0.1)
    trace = rig.trace.arrays()
    assert torque_excess(trace, nominal_runs[pose], first_periods_after(trace, EVENT)) <= 0.0
    rig.run_until(EVENT + 1.5)
    assert rig.supervisor.mode == ACTIVE, rig.supervisor.reason


def test_a_refusal_on_the_arming_period_resends_nothing_from_before_the_brake(robot_config, robot_layout) -> None:
    """The last torque is resent only within one armed stretch: refused on the period the drives re-arm (after a
    feedback cut), the law's torque from before the brake, for another pose and motion, does not go out again."""
    rig = armed(Rig(robot_config, robot_layout, POSES["reach"]))
    rig.run_until(EVENT)
    rig.run_until(EVENT + 0.08, feedback=False)
    assert rig.supervisor.mode == BRAKE
    track, sent = rig.stack.track, []

    def refuse_once(*args):
        rig.stack.track = track
        raise ValueError("injected refusal")
    rig.stack.track = refuse_once
    send = rig.drives.send_torques
    rig.drives.send_torques = lambda torque, *buses: (sent.append(np.array(torque)), send(torque, *buses))[1]
    while rig.stack.track is refuse_once:
        rig.period()
    refused = sent[-1]
    rig.period()
    assert rig.supervisor.mode == BRAKE and "refused its input" in rig.supervisor.reason
    assert not np.any(refused), refused


def test_a_reference_from_the_future_is_not_fresh(robot_config, robot_layout) -> None:
    """Stamped or arriving further ahead than max_reference_age (a clock step): the arm holds."""
    rig = armed(Rig(robot_config, robot_layout, None))
    ahead = 2 * rig.supervisor.settings.max_reference_age
    rig.run_until(EVENT)
    for _ in range(20):
        rig.period(reference=False)
        rig.supervisor.set_reference(TimedReference(ActuatorReference(*move(rig.start, 0.0)), rig.t + ahead,
                                                    rig.t, rig.t + ahead))
    assert rig.supervisor.mode == HOLD


@pytest.mark.parametrize("pose", POSES)
def test_estop_mid_motion_disarms_every_drive_until_cleared_and_activated(robot_config, robot_layout, pose) -> None:
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    assert not rig.supervisor.estop(rig.t)
    rig.run_until(EVENT + 0.3)
    assert rig.supervisor.mode == BRAKE and not any(rig.fake.armed())
    with pytest.raises(ValueError, match="clear_estop"):
        rig.supervisor.activate(rig.t)
    assert not rig.supervisor.clear_estop(rig.t)
    rig.run_until(EVENT + 0.6)
    rig.supervisor.activate(rig.t)
    rig.run_until(EVENT + 1.6)
    assert rig.supervisor.mode == ACTIVE
    assert rearm_kick(rig, EVENT + 0.6) <= 0.0


@pytest.mark.parametrize("pose", POSES)
def test_deactivate_mid_motion_stops_then_activate_tracks_again(robot_config, robot_layout, pose) -> None:
    rig = armed(Rig(robot_config, robot_layout, POSES[pose]))
    rig.run_until(EVENT)
    rig.supervisor.deactivate(rig.t)
    rig.run_until(EVENT + 1.5)
    assert rig.supervisor.mode == BRAKE and not any(rig.drives.armed.values())
    assert np.abs(rig.fake.plant.state.wheel_rate).max() < 0.05
    rig.supervisor.activate(rig.t)
    rig.run_until(EVENT + 2.5)
    assert rig.supervisor.mode == ACTIVE
    assert rearm_kick(rig, EVENT + 1.5) <= 0.0


def test_settings_refuse_a_sample_gap_beyond_the_state_age() -> None:
    with pytest.raises(ValueError, match="max_sample_gap"):
        replace(SupervisorSettings(), max_sample_gap=0.06)


def cruise(start: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every wheel up to CRUISE at 4 rad/s^2, then on at it; the arm still."""
    ramp = CRUISE / 4.0
    if t < ramp:
        w, dw, a = 2.0 * t * t, 4.0 * t, 4.0
    else:
        w, dw, a = 2.0 * ramp * ramp + CRUISE * (t - ramp), CRUISE, 0.0
    return (start + np.concatenate([np.full(4, w), np.zeros(6)]), np.concatenate([np.full(4, dw), np.zeros(6)]),
            np.concatenate([np.full(4, a), np.zeros(6)]))


def travel_after(rig: Rig, t0: float) -> float:
    trace = rig.trace.arrays()
    at = int(np.searchsorted(trace["time"], t0 - 1e-9))
    return float(np.linalg.norm(trace["base"][-1, :2] - trace["base"][at, :2]))


@pytest.mark.parametrize("how", ["feedback cut", "deactivate"])
def test_the_safe_state_stops_the_platform_by_the_drives_ramp(robot_config, robot_layout, how) -> None:
    """From 0.4 m/s the brake ramps the wheels to rest by their own velocity loop: within v^2/(2a) at
    wheel_stop_deceleration plus the detection delay (max_state_age + a period) at speed, and 50 % for the
    drive's velocity loop, which lags the ramp (the live-graph test this replaces had the same bound)."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=cruise))
    rig.run_until(MOVE_START + 2.5)
    speed = speeds(rig.trace.arrays())[1][-1]
    cut = rig.t
    if how == "deactivate":
        rig.supervisor.deactivate(cut)
    rig.run_until(cut + 2.0, feedback=how != "feedback cut")
    distance = travel_after(rig, cut)
    deceleration = StackOptions.from_parameters(controller_parameters()).wheel_stop_deceleration   # rad/s^2
    rim = deceleration * robot_config.platform.wheel_radius
    delay = rig.supervisor.settings.max_state_age + DT if how == "feedback cut" else DT
    assert distance <= 1.5 * (speed**2 / (2 * rim) + speed * delay), distance
    assert np.abs(rig.fake.plant.state.wheel_rate).max() < 0.05 and not any(rig.fake.armed())


@pytest.mark.parametrize("guard", [False, True], ids=["drives alone", "with platform_guard"])
def test_a_dead_controller_leaves_the_platform_to_the_guard(robot_config, robot_layout, guard) -> None:
    """The controller stops for good at 0.4 m/s (SIGKILL). Alone, the drives' watchdog idles the wheels and the
    platform coasts on; the guard ramps them to rest within 0.15 m (the issue's goal) and idles them."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=cruise, guard=guard))
    rig.run_until(MOVE_START + 2.5)
    speed = speeds(rig.trace.arrays())[1][-1]
    assert speed == pytest.approx(0.4, abs=0.02), speed
    killed = rig.t
    rig.run_until(killed + 3.0, controller_runs=False)
    distance = travel_after(rig, killed)
    assert np.abs(rig.fake.plant.state.wheel_rate).max() < 0.05 or not guard
    if guard:
        assert distance < 0.15, distance
        assert rig.guard.state == STOPPED and not any(rig.fake.armed())
    else:
        assert distance > 0.25, distance        # the defect: measured 0.56 m on the process stack


def test_after_the_guard_took_over_the_controller_faults_until_activated(robot_config, robot_layout) -> None:
    """A 1 s stall: the guard stops the platform; the controller, running again, sees that another host set its
    wheels' control mode and latches a fault; activate (Clear_Errors) is the way back, and the guard watches."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=cruise, guard=True))
    rig.run_until(3.0)
    stalled = rig.t
    rig.run_until(stalled + 1.0, controller_runs=False)
    assert travel_after(rig, stalled) < 0.15
    rig.run_until(stalled + 1.2)
    assert rig.supervisor.mode == FAULT and "another host" in rig.supervisor.reason
    rig.supervisor.activate(rig.t)
    rig.run_until(stalled + 3.0)
    assert rig.guard.state == "watching" and rig.supervisor.mode == ACTIVE, rig.supervisor.reason


def test_a_whole_machine_stall_is_not_taken_for_a_dead_controller(robot_config, robot_layout) -> None:
    """Controller and drives' feedback both silent for 90 ms (the fake's process stalled too: the whole machine,
    seen on this one): the guard does not take over, and the controller, heard again, tracks on."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=cruise, guard=True))
    rig.run_until(3.0)
    stalled = rig.t
    rig.run_until(stalled + 0.09, controller_runs=False, feedback=False)
    rig.run_until(stalled + 0.5)
    assert rig.guard.takeovers == 0 and rig.guard.state == "watching"
    assert rig.supervisor.mode == ACTIVE, rig.supervisor.reason


def test_an_emergency_stop_is_not_taken_for_a_dead_controller(robot_config, robot_layout) -> None:
    """After ~/estop the controller commands nothing more (every drive disarmed): the guard saw the Estop
    frames and takes nothing over (before: it did after about 40 % of Estops, until the next heartbeat)."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=cruise, guard=True))
    rig.run_until(3.0)
    assert not rig.supervisor.estop(rig.t)
    rig.run_until(rig.t + 0.5)
    assert rig.guard.takeovers == 0 and rig.guard.state == "watching"


def test_activate_during_the_guards_ramp_hands_the_wheels_back_without_idling_them(robot_config,
                                                                                   robot_layout) -> None:
    """The guard is still ramping when activate clears the drives' errors and re-arms: it stands down at once
    (before: it went on and idled the wheels the controller had armed, then stayed off)."""
    rig = Rig(robot_config, robot_layout, None, profile=cruise, guard=True)
    rig.guard.deceleration = 3.0                   # a slow ramp: still running when the controller comes back
    armed(rig)
    rig.run_until(3.0)
    rig.run_until(3.3, controller_runs=False)
    rig.run_until(3.35)                            # back: it sees the guard's frames and faults
    assert rig.guard.state == "stopping" and rig.supervisor.mode == FAULT
    rig.supervisor.deactivate(rig.t)
    rig.supervisor.disarm_all()
    rig.supervisor.activate(rig.t)
    rig.run_until(5.0)
    assert rig.guard.state == "watching" and rig.supervisor.mode == ACTIVE, rig.supervisor.reason
    assert all(a.powered for a in rig.fake.emulators["wheels"].axes)


def test_a_params_file_with_gains_beyond_the_actuators_is_refused_at_start(robot_config) -> None:
    """As at run time (before: a params file's hold.kp 1e5 built, and then refused every later change)."""
    with pytest.raises(ValueError, match="hold.kp"):
        stack_from_parameters(robot_config, {**controller_parameters(), "hold.kp": [0.0] * 4 + [1e5] * 6})


PLANNER_LATE = 1.75
"""s after activation that the planner's first reference came in the failing start-ups the issue logged."""


def startup_offsets(robot, layout, posture, settings: SupervisorSettings, planner_late: float
                    ) -> tuple[float, float]:
    """Start-up with a planner that sends its first reference ``planner_late`` s after activation, re-seeded at
    the measured pose until the law tracks (as task_arbitration does): (rad, the arm's largest offset from its
    posture at start 2 s after tracking began; s from activation to tracking)."""
    rig = Rig(robot, layout, posture, settings, reseed=True)
    start = rig.fake.plant.state.q.copy()
    rig.run_until(planner_late, reference=False)
    rig.run_until(planner_late + 4.0, moving=False)
    began = rig.trace.time[rig.trace.mode.index(ACTIVE)]
    at = int(np.searchsorted(rig.trace.time, began + 2.0))
    return float(np.abs(rig.trace.q[at] - start).max()), began


@pytest.mark.parametrize("planner_late", [0.0, PLANNER_LATE], ids=["planner from the start", "planner late"])
@pytest.mark.parametrize("pose", POSES)
def test_start_up_tracks_once_the_law_holds_the_armed_pose(robot_config, robot_layout, pose, planner_late) -> None:
    """Issue 20's start-up goal: every start within 1 mrad of the armed pose 2 s after tracking begins, under
    the fake's payload (which the law's model does not know). Without the settling the planner takes up the
    sag of the hold's empty integral as its reference (and keeps it: the reference is what the law tracks)."""
    offset, began = startup_offsets(robot_config, robot_layout, POSES[pose], SupervisorSettings(), planner_late)
    assert offset <= SupervisorSettings().settle_tolerance, offset
    assert began < max(planner_late, 1.0) + 0.1      # settled, it did not time out
    if planner_late:
        unsettled, _ = startup_offsets(robot_config, robot_layout, POSES[pose], SupervisorSettings(settle_timeout=0.0),
                                       planner_late)
        assert unsettled > 1e-3, unsettled


def held_still(start: np.ndarray, _t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A reference that keeps the start pose."""
    return start, np.zeros(10), np.zeros(10)


HOLD_MARGIN = np.array([15.0, 15.0, 15.0, 3.0, 3.0, 3.0])
"""N m: 10 % of each arm joint's effort limit, over the nominal gravity, is what holding still may take."""


def test_the_laws_integral_holds_the_payload_through_a_hold(robot_config, robot_layout) -> None:
    """active -> hold (reference stale) -> active: the surface integral that carries the payload the model lacks
    (the fake's 1.5 kg) is kept, so the arm does not sag when tracking resumes (reset, it sagged 8 mrad on
    wrist_1 on the live graph), and the error-rate filter restarts from the measured rate, not from the one it
    had before the hold (made 3 rad/s on every joint here: kept, it moved the arm 44 mrad)."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=held_still))
    rig.run_until(2.0)
    law = rig.stack.controller
    held = law.gains.integral_gain * law.integral.sigma
    assert np.abs(held).max() > 0.5, held
    rig.run_until(2.3, reference=False)
    assert rig.supervisor.mode == HOLD
    law.gains = replace(law.gains, error_rate_filter=0.02)
    law.rate_filter.rate = np.full(10, 3.0)
    rig.run_until(2.8)
    trace = rig.trace.arrays()
    after = trace["time"] > 2.3
    assert trace["mode"][-1] == ACTIVE
    worst = float(np.abs(trace["q"][after] - rig.start[4:]).max())
    assert worst < 2e-3, worst
    np.testing.assert_allclose(law.gains.integral_gain * law.integral.sigma, held, rtol=0.2, atol=0.2)


def test_arming_through_a_hold_starts_the_law_afresh(robot_config, robot_layout) -> None:
    """deactivate, then activate with no fresh reference: the supervisor arms into hold. The law's integral from
    before (forced far past its limit here, as a collision could have wound it) must not come back with it: the
    arm gets what holding it needs (with it back: a 122 N m step on shoulder_lift on the live graph)."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=held_still))
    rig.run_until(1.5)
    rig.supervisor.deactivate(rig.t)
    rig.run_until(2.5, reference=False)
    law = rig.stack.controller
    law.integral.sigma[:] = 1e3
    rig.supervisor.activate(rig.t)
    rig.run_until(3.0, reference=False)
    trace = rig.trace.arrays()
    armed_into = (trace["time"] > 2.5) & (trace["mode"] == HOLD)
    assert armed_into.sum() >= 50 and trace["mode"][-1] == HOLD
    # Reset on arming: what it holds now it gathered in this hold (the payload's, about 1e-2), not the 1e3.
    assert np.abs(law.integral.sigma).max() < 0.1, law.integral.sigma
    arm = nominal_arm_cache()
    rows = np.flatnonzero(armed_into)[1:]               # a period's torque is what the period before applied
    excess = np.array([np.abs(trace["torque"][i, 4:] - arm.gravity(trace["q"][i])) for i in rows]).max(axis=0)
    assert np.all(excess <= HOLD_MARGIN), excess
    assert np.abs(trace["torque"][rows, :4]).max() <= 1.0


def test_the_holds_wheel_damping_is_scaled_to_the_mode_that_moves_only_the_wheels(mecanum, platform_dynamics,
                                                                                   robot_config) -> None:
    """In hold, the wheels' PD damps the mode that turns them against each other, n = (1, -1, -1, 1) / 2 with
    J_c n = 0, with its gain scaled to that mode's inertia, J_w / ((R/4)^2 (2 m + J_z / (W+L)^2) + J_w) from the
    robot's numbers (before: the full per-wheel damping, which limit-cycles the mode), and a wheel rate along
    the platform's forward mode p = (1, 1, 1, 1) / 2 with the full gain. The deployed stack, as the node
    builds it."""
    params = controller_parameters()
    stack = stack_from_parameters(robot_config, params)
    m, j_z, j_w = platform_dynamics.translating_mass, platform_dynamics.yaw_inertia, platform_dynamics.wheel_inertia
    diagonal = (mecanum.wheel_radius / 4) ** 2 * (2 * m + j_z / (mecanum.half_track + mecanum.half_wheelbase) ** 2)
    kd = np.asarray(params["hold.kd"][:4])
    assert np.ptp(kd) == 0.0 and kd[0] > 0.0, kd
    start = np.concatenate([np.zeros(4), robot_config.arm.home_posture])
    internal, forward = np.array([1.0, -1.0, -1.0, 1.0]) / 2, np.ones(4) / 2
    target = stack.stop_from(start, np.zeros(10)).sample(0.0)
    at_rest = stack.hold_torque(start, np.zeros(10), target)
    kicked = {name: stack.hold_torque(start, np.concatenate([3.0 * mode, np.zeros(6)]), target)
              for name, mode in (("internal", internal), ("forward", forward))}
    np.testing.assert_allclose(kicked["internal"][:4] - at_rest[:4], -kd[0] * j_w / (diagonal + j_w) * 3.0 * internal,
                               rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(kicked["forward"][:4] - at_rest[:4], -kd[0] * 3.0 * forward, rtol=1e-9)


def test_a_shutdown_stop_begun_again_goes_on_with_the_one_running(robot_config, robot_layout) -> None:
    """The shutdown's stop at 0.4 m/s (receiving already stopped, so the last state is the one before it), and
    0.3 s into the ramp a second shutdown (a control process told to end while it stops): the ramp goes on.
    Started again from that last state, it commanded the wheels back up to the speed before the stop."""
    rig = armed(Rig(robot_config, robot_layout, None, profile=cruise))
    rig.run_until(MOVE_START + 2.5)
    rates = []

    def shutdown_periods(n: int) -> None:
        for _ in range(n):                   # the shutdown's loop: no feedback cycles, the stop stepped
            rig.period(controller_runs=False)
            rig.supervisor.continue_shutdown_stop(rig.t)
            rates.append(float(np.abs(rig.fake.plant.state.wheel_rate).max()))
    rig.supervisor.begin_shutdown_stop(rig.t)
    shutdown_periods(75)
    rig.supervisor.begin_shutdown_stop(rig.t)
    shutdown_periods(50)
    assert rates[0] > 3.0 and max(rates[75:]) <= rates[74] + 0.05, (rates[0], rates[74], max(rates[75:]))
