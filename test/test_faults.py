"""The controller node under faults, from outside it, where a graph is what is tested: the ROS surface of drive
faults (per-drive diagnostics), Estop's frames before its reply, junk frames on the real receive path, and the
node's timing of references (issue 10). The supervisor's modes, stops, debounce and every bumpless
transition are test_supervisor_scenarios.py's, in simulated time (issue 20).

The fake hardware and the controller run in one graph on virtual CAN; the probe plays the reference (no
planner) so that its loss, steps and returns happen exactly when a test wants them; other "hosts" on the
bus are plain python-can buses on the same channels. Torques are judged against what holding the arm
still needs: the nominal model's gravity at the true posture, plus a margin for the payload the model
lacks (1.5 kg at the flange) and the PD's correction of it.
"""
from __future__ import annotations

import contextlib
import time

import can
import numpy as np
import pytest
from conftest import smooth_move, still
from diagnostic_msgs.msg import DiagnosticArray
from harness import ReferenceFeed, activate, deactivate, sim_graph
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from mobmanip_ros.control.loop_health import MIN_RATE_FRACTION
from mobmanip_ros.hardware.protocol import (
    AXIS_ERROR_ESTOP_REQUESTED,
    AxisState,
    CanSimpleCodec,
    MessageId,
    split_arbitration_id,
)
from mobmanip_ros.nodes.fake_hardware import FakeHardware
from mobmanip_ros.nodes.hybrid_controller import HybridControllerNode
from mobmanip_ros.ros import diagnostics

pytestmark = pytest.mark.live

EFFORT, TRUTH, DIAG = "/effort_command", "/fake_hardware/ground_truth/odom", "/diagnostics"
HOLD_MARGIN = np.array([15.0, 15.0, 15.0, 3.0, 3.0, 3.0])
"""N m: 10 % of each arm joint's effort limit, over the nominal gravity, is what holding still may take."""
WHEEL_MARGIN = 1.0
"""N m on a wheel at rest."""
CODEC = CanSimpleCodec()


def start_position(fake) -> np.ndarray:
    s = fake.plant.state
    return np.concatenate([s.wheel_angle, s.q])


def controller_graph(**per_controller):
    g = sim_graph(stack=(FakeHardware, HybridControllerNode), per_node={"hybrid_controller": per_controller})
    return g


def record(g) -> None:
    g.probe.record(EFFORT, JointState)
    g.probe.record(DIAG, DiagnosticArray)
    g.probe.record(TRUTH, Odometry)


def efforts_between(g, t0: float, t1: float) -> np.ndarray:
    return np.array([m.effort for t, m in g.probe.messages[EFFORT] if t0 <= t <= t1])


def assert_holding_torques(g, efforts: np.ndarray, arm_dynamics, what: str) -> None:
    """Every torque row is what holding the arm still needs, and the wheels get next to nothing."""
    assert len(efforts) >= 10, f"{what}: only {len(efforts)} control periods seen"
    gravity = arm_dynamics.gravity(g.nodes["fake_hardware"].plant.state.q)
    armed = np.any(efforts != 0.0, axis=1)          # periods in brake send no torque
    arm_excess = np.abs(efforts[armed, 4:] - gravity).max(axis=0) if armed.any() else np.zeros(6)
    print(f"{what}: arm torque off gravity by at most {np.round(arm_excess, 2)} N m, wheels "
          f"{np.abs(efforts[:, :4]).max():.2f} N m")
    assert np.all(arm_excess <= HOLD_MARGIN), f"{what}: arm torque off gravity by {np.round(arm_excess, 2)} N m"
    assert np.abs(efforts[:, :4]).max() <= WHEEL_MARGIN, f"{what}: wheel torque {np.abs(efforts[:, :4]).max():.2f}"


def controller_status(g) -> DiagnosticArray | None:
    for _, arr in reversed(g.probe.messages[DIAG]):
        for s in arr.status:
            if s.name == "hybrid_controller: control loop":
                return s
    return None


def test_a_reference_step_is_slewed_within_limits_and_reported(arm_dynamics) -> None:
    """A rogue +1 rad shoulder_lift step: followed at the limiter's rate, never at the effort limit."""
    with controller_graph() as g:
        record(g)
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        a = start_position(fake)
        feed = armed_graph(g, controller, fake)
        try:
            time.sleep(0.3)
            stepped = a.copy()
            stepped[5] += 1.0
            t0 = time.monotonic()
            feed.play(still(stepped))
            speeds = []
            while time.monotonic() - t0 < 2.5:
                speeds.append(abs(fake.plant.state.q_dot[1]))
                time.sleep(0.01)
            efforts = efforts_between(g, t0, time.monotonic())
            assert abs(fake.plant.state.q[1] - stepped[5]) < 0.01, "the step is reached, slewed"
            limit = controller.loop.stack.effort_limits[5]
            print(f"+1 rad step: shoulder_lift torque at most {np.abs(efforts[:, 5]).max():.1f} N m, speed at most "
                  f"{max(speeds):.2f} rad/s")
            assert np.abs(efforts[:, 5]).max() < 0.8 * limit, f"shoulder torque {np.abs(efforts[:, 5]).max():.1f}"
            assert max(speeds) <= 1.1 * np.sqrt(controller.params["reference_joint_acceleration_limit"] * 1.0)
            g.wait_for(lambda: controller_status(g) is not None and int(diagnostics.value(
                controller_status(g), "reference_limited_periods")) > 0, 1.0, "the limiting reported")
        finally:
            feed.close()


def cruise(speed: float, mecanum, arm: np.ndarray, ramp: float = 1.0):
    """Wheels up to a forward platform ``speed`` (m/s) over ``ramp`` s, then steady; the arm still."""
    rates = mecanum.wheel_rates(np.array([speed, 0.0, 0.0]))
    def profile(t: float):
        s = min(t / ramp, 1.0)
        travelled = np.where(t < ramp, 0.5 * t * t / ramp, 0.5 * ramp + (t - ramp))
        position = np.concatenate([rates * travelled, arm])
        velocity = np.concatenate([rates * s, np.zeros(6)])
        acceleration = np.concatenate([rates / ramp * (t < ramp), np.zeros(6)])
        return position, velocity, acceleration
    return profile


@contextlib.contextmanager
def cruising(g, mecanum, seconds: float):
    """The controller tracking a 0.4 m/s forward cruise for ``seconds`` before the body runs; the feed
    goes on until the block ends."""
    fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
    feed = ReferenceFeed(g, controller.names, cruise(0.4, mecanum, fake.plant.state.q.copy()))
    try:
        feed.play()
        g.wait_for(lambda: controller.mode == "active", 5.0, "active")
        time.sleep(seconds)
        yield
    finally:
        feed.close()


class FrameCounter:
    """Another host on a bus: counts the axis-state requests on it, per node, with their times."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.requests: list[tuple[float, int, int]] = []    # (time, node, requested state)
        self.order: list[tuple[int, int, bytes]] = []        # (message id, node, data) of those and torque frames
        self._notifier = can.Notifier(self.bus, [self._on])

    def _on(self, msg: can.Message) -> None:
        node, message = split_arbitration_id(msg.arbitration_id)
        if msg.is_error_frame or message not in (MessageId.SET_AXIS_STATE, MessageId.SET_INPUT_TORQUE):
            return
        self.order.append((message, node, bytes(msg.data)))
        if message == MessageId.SET_AXIS_STATE:
            self.requests.append((time.monotonic(), node, int.from_bytes(msg.data[:4], "little")))

    def zeroed_before_closed_loop(self, node: int) -> bool:
        """The node's last torque setpoint before its first closed-loop request was 0 N m."""
        last_torque = None
        for message, n, data in self.order:
            if n != node:
                continue
            if message == MessageId.SET_INPUT_TORQUE:
                last_torque = CODEC.decode((n << 5) | message, data)
            elif int.from_bytes(data[:4], "little") == AxisState.CLOSED_LOOP_CONTROL:
                return last_torque is not None and last_torque.torque == 0.0
        return False

    def close(self) -> None:
        self._notifier.stop()
        self.bus.shutdown()


def test_estop_mid_motion_disarms_every_drive_and_it_stays_so_until_reset(mecanum) -> None:
    """~/estop while the platform drives: every drive gets ODrive's Estop frame before the reply and is
    disarmed by it (its error says ESTOP_REQUESTED), the node is inactive, however fresh the inputs stay;
    activate is refused until ~/clear_estop, which arms nothing by itself; then activate re-arms."""
    with controller_graph() as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        with cruising(g, mecanum, 1.5):
            assert np.linalg.norm(fake.plant.body_twist()[:2]) > 0.2, "the platform was not moving"
            with fake._lock:
                before = fake.periods                    # the drive periods run before the request
            reply = g.probe.call(Trigger, "/hybrid_controller/estop", Trigger.Request())
            with fake._lock:
                at_reply = fake.periods
            assert reply.success, reply.message
            # The frames went out before the reply; every drive is off by the drives' next period after it,
            # counted in the drives' own periods (whenever this machine runs them), not in wall time.
            g.wait_for(lambda: all(not a.powered for a in fake._axes), 3 * controller.loop.dt + 0.1, "every drive off")
            assert all(before < p <= at_reply + 1 for p in fake.disarmed_in_period), \
                (before, at_reply, fake.disarmed_in_period)
            assert all(a.error & AXIS_ERROR_ESTOP_REQUESTED for a in fake._axes)
            time.sleep(1.0)                             # the reference and the feedback stay fresh
            assert not any(a.powered for a in fake._axes)
            assert "emergency stop" in controller.reason, controller.reason
            assert controller.lifecycle_state == "inactive"
            assert not deactivate(g), "already inactive"
            assert "emergency stop" in controller.reason, "the refused transition must not hide the emergency stop"
            assert not activate(g), "an emergency stop needs its explicit reset first"
            assert not any(a.powered for a in fake._axes)
            reply = g.probe.call(Trigger, "/hybrid_controller/clear_estop", Trigger.Request())
            assert reply.success, reply.message
            g.wait_for(lambda: not any(a.error for a in fake._axes), 1.0, "the drives' errors cleared")
            time.sleep(0.3)
            assert not any(a.powered for a in fake._axes), "the reset alone arms nothing"
            assert activate(g)
            g.wait_for(lambda: controller.mode == "active", 3.0, "active after activate")


def test_a_drive_reporting_an_estop_keeps_the_controller_from_activating() -> None:
    """A controller that did not see the Estop (restarted since) learns it from a drive's heartbeat: activate
    is refused while one says ESTOP_REQUESTED, until ~/clear_estop."""
    with controller_graph(initial_state="inactive") as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        other = can.Bus(interface="virtual", channel=g.channels["arm_bus_channel"])
        try:
            other.send(can.Message(arbitration_id=CODEC.encode_estop(3)[0], data=b"", is_extended_id=False))
            g.wait_for(lambda: fake._axes[7].error & AXIS_ERROR_ESTOP_REQUESTED, 1.0, "wrist_1 estopped")
            trackers = controller.loop.drives.trackers.values()
            g.wait_for(lambda: any(error & AXIS_ERROR_ESTOP_REQUESTED for tracker in trackers
                                   for _j, _s, error, _t in tracker.axis_status()), 2.0, "its heartbeat seen")
        finally:
            other.shutdown()
        assert not activate(g)
        assert controller.lifecycle_state == "inactive" and not any(a.powered for a in fake._axes)
        assert g.probe.call(Trigger, "/hybrid_controller/clear_estop", Trigger.Request()).success
        time.sleep(0.3)                     # the drives' next heartbeats, clean
        assert activate(g)


def test_a_started_controller_leaves_the_drives_idle_until_activated() -> None:
    """initial_state inactive, the robot's setting: a start (a restart after a crash is one) with fresh state
    and reference arms nothing, however long; activate does."""
    with controller_graph(initial_state="inactive") as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        counter = FrameCounter(g.channels["arm_bus_channel"])
        feed = ReferenceFeed(g, controller.names, still(start_position(fake)))
        try:
            feed.play()
            time.sleep(1.5)
            assert controller.lifecycle_state == "inactive"
            assert controller.mode == "brake" and "activate" in controller.reason, controller.reason
            assert not any(a.powered for a in fake._axes)
            assert not [r for r in counter.requests if r[2] == AxisState.CLOSED_LOOP_CONTROL]
            assert activate(g)
            g.wait_for(lambda: controller.mode == "active", 2.0, "active after activate")
            g.wait_for(lambda: all(a.powered for a in fake._axes), 1.0, "every drive armed")
            # A real drive keeps its last input_torque across IDLE: each gets a zero setpoint before closed loop.
            assert all(counter.zeroed_before_closed_loop(d.node_id) for d in controller.loop.drives.layout.drives[4:])
        finally:
            feed.close()
            counter.close()


def drive_status(g, joint: str):
    arr = g.probe.latest(DIAG)
    for _, arr in reversed(g.probe.messages[DIAG]):
        for s in arr.status:
            if s.name == f"hybrid_controller: drive {joint}":
                return s
    return None


@contextlib.contextmanager
def armed_controller(recorded: bool = True):
    """The fake and the controller composed (``record``ed when asked), tracking a still reference at the start
    position: yields (graph, fake, controller, feed, start position) and closes the feed after."""
    with controller_graph() as g:
        if recorded:
            record(g)
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        start = start_position(fake)
        feed = armed_graph(g, controller, fake)
        try:
            yield g, fake, controller, feed, start
        finally:
            feed.close()


def armed_graph(g, controller, fake) -> ReferenceFeed:
    feed = ReferenceFeed(g, controller.names, still(start_position(fake)))
    feed.play()
    g.wait_for(lambda: controller.mode == "active", 5.0, "active")
    return feed


def test_a_faulted_drive_latches_a_fault_reported_per_drive() -> None:
    """A heartbeat with an axis error (a drive leaving closed loop is test_supervisor_scenarios' reboot)."""
    with controller_graph() as g:
        record(g)
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        feed = armed_graph(g, controller, fake)
        other = can.Bus(interface="virtual", channel=g.channels["arm_bus_channel"])
        try:
            time.sleep(0.5)
            can_id, data = CODEC.encode_heartbeat(2, axis_error=0x40, axis_state=AxisState.CLOSED_LOOP_CONTROL)
            other.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
            g.wait_for(lambda: controller.mode == "fault", 1.0, "fault")
            assert "elbow_joint" in controller.reason
            g.wait_for(lambda: (s := drive_status(g, "elbow_joint")) is not None and s.level == diagnostics.ERROR,
                       1.0, "the elbow's own diagnostic status in ERROR")
            s = drive_status(g, "elbow_joint")
            assert s.hardware_id == f"{g.channels['arm_bus_channel']}:2"
            assert drive_status(g, "shoulder_pan_joint").level == diagnostics.OK
            time.sleep(1.0)
            assert controller.mode == "fault", "no automatic recovery"
            assert controller.lifecycle_state == "inactive"
            assert not any(a.powered for a in fake._axes[4:])
            assert activate(g)
            g.wait_for(lambda: controller.mode == "active", 2.0, "active after activate")
        finally:
            other.shutdown()
            feed.close()


def test_error_and_remote_frames_change_nothing(arm_dynamics) -> None:
    """socketcan delivers error frames; one with error class 0x009 used to become wheel 0's encoder."""
    with controller_graph() as g:
        record(g)
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        feed = armed_graph(g, controller, fake)
        buses = [can.Bus(interface="virtual", channel=g.channels[c]) for c in ("wheel_bus_channel", "arm_bus_channel")]
        try:
            time.sleep(0.5)
            t0 = time.monotonic()
            for i in range(1000):
                for bus in buses:
                    # Standard ids that pass the controller's filter for encoder estimates.
                    bus.send(can.Message(arbitration_id=0x009, data=bytes(8), is_error_frame=True,
                                         is_extended_id=False))
                    bus.send(can.Message(arbitration_id=(i % 6) << 5 | 0x009, is_remote_frame=True, dlc=8,
                                         is_extended_id=False))
                time.sleep(0.002)
            assert controller.mode == "active"
            assert_holding_torques(g, efforts_between(g, t0, time.monotonic()), arm_dynamics, "under junk frames")
            tracker = controller.loop.drives.trackers["arm"]
            g.wait_for(lambda: tracker.health().rejected["error_frame"] >= 1000
                       and tracker.health().rejected["remote_frame"] >= 1000, 2.0, "every junk frame counted")
        finally:
            for bus in buses:
                bus.shutdown()
            feed.close()


def test_a_loop_that_misses_its_rate_is_reported() -> None:
    """Feedback at 82 Hz for a controller configured for 100 Hz: before, /diagnostics said OK."""
    g = sim_graph(stack=(FakeHardware, HybridControllerNode), per_node={"fake_hardware": {"control_rate": 82.0}})
    with g:
        record(g)
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        feed = armed_graph(g, controller, fake)
        try:
            time.sleep(1.5)
            s = controller_status(g)
            assert s.level == diagnostics.WARN
            # The warning is for the rate: below MIN_RATE_FRACTION of the configured 100 Hz. The figure itself
            # is cycles over one report's window, so a bunch of cycles after a stall moves it either way
            # (74.9 and 87.8 Hz seen on clean clones); its arithmetic is test_loop_health.py's.
            assert float(diagnostics.value(s, "achieved_rate_hz")) < MIN_RATE_FRACTION * 100.0
        finally:
            feed.close()


def test_a_drive_without_heartbeats_is_stale_in_diagnostics() -> None:
    """Per-drive levels come from the drive's state: OK while its heartbeats come, STALE once they stop
    (feedback cut), OK again when they return."""
    with controller_graph(diagnostics_rate=20.0) as g:
        record(g)
        g.wait_for(lambda: (s := drive_status(g, "elbow_joint")) is not None and s.level == diagnostics.OK, 3.0,
                   "the elbow's status OK")
        g.probe.call(SetBool, "/fake_hardware/set_feedback_enabled", SetBool.Request(data=False))
        g.wait_for(lambda: drive_status(g, "elbow_joint").level == diagnostics.STALE, 2.0, "the elbow STALE")
        assert "no heartbeat" in drive_status(g, "elbow_joint").message
        g.probe.call(SetBool, "/fake_hardware/set_feedback_enabled", SetBool.Request(data=True))
        g.wait_for(lambda: drive_status(g, "elbow_joint").level != diagnostics.STALE, 2.0, "the elbow back")


def led_move(g, actuator: int, distance: float, duration: float, lead: float):
    """Armed on a still reference, then ``actuator`` moved ``distance`` along a cosine in ``duration`` s by a feed
    that sends each point ``lead`` s ahead: (fake, controller, start, feed, profile)."""
    fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
    start = start_position(fake)
    feed = armed_graph(g, controller, fake)
    delta = np.zeros(10)
    delta[actuator] = distance
    profile = smooth_move(start, delta, duration)
    feed.lead = lead
    feed.play(profile)
    return fake, controller, start, feed, profile


def test_a_reference_for_an_instant_beyond_max_reference_age_is_refused_and_the_arm_holds() -> None:
    with controller_graph() as g:
        # "Reach it in 1000 s", as in a multi-point trajectory: not what this topic's points mean.
        fake, controller, start, feed, _ = led_move(g, 4, 0.5, 2.0, 1000.0)
        try:
            g.wait_for(lambda: controller.mode == "hold", 1.0, "hold on references it refuses")
            time.sleep(0.5)
            assert controller.mode == "hold"
            assert abs(fake.plant.state.q[0] - start[4]) < 5e-3      # the refused motion did not happen
        finally:
            feed.close()
