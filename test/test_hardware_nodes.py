"""Closed-loop tests of the hardware path on the fake hardware: odometry, joint states, staleness, bus health."""
from __future__ import annotations

import contextlib
import time

import can
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from harness import BusDriver, RosGraph, wheel_twist_tracker
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger

from mobmanip_ros.hardware import bus
from mobmanip_ros.nodes import fake_hardware
from mobmanip_ros.nodes.arm_joint_state import ArmJointState
from mobmanip_ros.nodes.fake_hardware import FakeHardware
from mobmanip_ros.nodes.wheel_odometry import WheelOdometry
from mobmanip_ros.ros import diagnostics
from mobmanip_ros.ros.conversions import planar_pose, seconds_from_stamp

pytestmark = pytest.mark.live

ODOM, TRUTH, DIAG = "/odom", "/fake_hardware/ground_truth/odom", "/diagnostics"


def record_state_topics(g: RosGraph) -> None:
    g.probe.record(ODOM, Odometry)
    g.probe.record(TRUTH, Odometry)
    g.probe.record(DIAG, DiagnosticArray)
    g.probe.record("/joint_states", JointState)
    g.probe.record("/wheel_states", JointState)


def drive(g: RosGraph, mecanum, robot_layout, profile, duration: float) -> float:
    """Drive the platform along ``profile`` (body twist of time) for ``duration`` s; returns path length (m)."""
    with BusDriver(g.channels["wheel_bus_channel"], robot_layout.on_bus("wheels"),
                   wheel_twist_tracker(mecanum, profile)):
        t0 = time.monotonic()
        path, last = 0.0, None
        while time.monotonic() - t0 < duration:
            time.sleep(0.05)
            truth = g.probe.latest(TRUTH)
            if truth is not None:
                xy = planar_pose(truth)[:2]
                path += 0.0 if last is None else float(np.linalg.norm(xy - last))
                last = xy
    time.sleep(0.5)  # drives idle, platform rolls out
    return path


def aligned_error(g: RosGraph) -> float:
    """Position error of the newest /odom that ground truth brackets, against ground truth at its stamp."""
    truth = [(seconds_from_stamp(m.header.stamp), planar_pose(m)[:2]) for _, m in g.probe.messages[TRUTH][-20:]]
    for _, odom in reversed(g.probe.messages[ODOM][-50:]):
        t = seconds_from_stamp(odom.header.stamp)
        for (t0, p0), (t1, p1) in zip(truth, truth[1:], strict=False):
            if t0 <= t <= t1:
                expected = p0 + (p1 - p0) * ((t - t0) / (t1 - t0) if t1 > t0 else 0.0)
                return float(np.linalg.norm(planar_pose(odom)[:2] - expected))
    raise AssertionError("no /odom message inside the recorded ground truth")


NOISY = {"position_noise_std": 1e-4, "velocity_noise_std": 1e-3, "seed": 7}


def circle(t: float) -> np.ndarray:
    return np.array([0.5, 0.0, 1.0])


def test_odometry_follows_ground_truth(mecanum, robot_layout) -> None:
    """A circle: x, y and yaw all change (Eq. 1's three rates at once; test_odometry.py checks the geometry)."""
    profile, duration = circle, 6.3
    with RosGraph([FakeHardware, WheelOdometry], {**NOISY}) as g:
        record_state_topics(g)
        g.wait_for(lambda: g.probe.latest(ODOM) is not None, 5.0, "first /odom")
        path = drive(g, mecanum, robot_layout, profile, duration)
        assert path > 2.0, f"the platform barely moved ({path:.2f} m)"
        error = aligned_error(g)     # the platform still rolls out: compared at the same instant
        assert error < 0.005 * path, f"odometry off by {error * 1000:.1f} mm after {path:.2f} m"
        # The drive was two-dimensional (a circle, not a line): the check covers x, y and yaw.
        xy = np.array([planar_pose(m)[:2] for _, m in g.probe.messages[TRUTH]])
        assert np.all(np.ptp(xy, axis=0) > 0.3), np.ptp(xy, axis=0)
        # The estimate and the truth in frames of their own: in one TF tree they would be one frame, two poses.
        truth, odom = g.probe.latest(TRUTH), g.probe.latest(ODOM)
        assert (truth.header.frame_id, truth.child_frame_id) == ("sim/odom", "sim/base_link")
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")


WHEEL_RATES = np.full(4, 15.0)
"""rad/s: straight ahead at 1.2 m/s, reached in 1.5 s."""


def test_a_late_drive_period_is_a_late_sample_not_a_jump(monkeypatch, mecanum, robot_layout) -> None:
    # At the robot's 250 Hz the drives hold 15 rad/s in their own velocity loops, so the plant's motion does not
    # depend on this process's timing. On a loaded machine the fake's clock thread can be held up between sampling
    # the plant and sending its frames: here every 100th send (two per period) waits 30 ms. Each frame carries
    # the instant it reports, so the host sees a late sample. (Stamped at send, as before, the next sample
    # seemed to have made 30 ms of motion in one period: implausible_jump rejections, re-baselined wheels and
    # odometry that lost their increment.)
    sends, send = [0], fake_hardware.send_frames

    def late_send(*args, **kwargs) -> None:
        sends[0] += 1
        if sends[0] % 100 == 0:
            time.sleep(0.03)
        send(*args, **kwargs)

    monkeypatch.setattr(fake_hardware, "send_frames", late_send)
    with RosGraph([FakeHardware, WheelOdometry], {"control_rate": 250.0}) as g:
        record_state_topics(g)

        def path_driven() -> float:
            truth = g.probe.latest(TRUTH)
            return 0.0 if truth is None else float(np.linalg.norm(planar_pose(truth)[:2]))
        g.wait_for(lambda: g.probe.latest(ODOM) is not None, 5.0, "first /odom")
        with BusDriver(g.channels["wheel_bus_channel"], robot_layout.on_bus("wheels"),
                       lambda t, _: WHEEL_RATES * min(1.0, t / 1.5), velocity_mode=True):    # no wheel slip
            # Eight late periods or more, however slowly a loaded machine lets the fake send them.
            g.wait_for(lambda: sends[0] > 800 and path_driven() > 2.5, 20.0, "800 sends and 2.5 m")
        time.sleep(0.5)
        path = path_driven()
        health = g.nodes["wheel_odometry"].tracker.health()
        assert not health.rejected and not health.rebaselined, health
        assert aligned_error(g) < 0.005 * path


def test_the_fake_stamps_its_frames_itself_only_where_the_bus_lets_it(monkeypatch) -> None:
    # socketcan (vcan too) stamps frames in the kernel and refuses preserve_timestamps: the fake must still
    # configure there, as config/fake_hardware.yaml and the README's vcan set-up have it.
    asked: dict[str, bool] = {}

    def recording_open_buses(interface, channels, bitrate, message_ids=None, preserve_timestamps=False):
        with pytest.raises(ValueError, match="preserve_timestamps") if interface == "socketcan" and \
                preserve_timestamps else contextlib.nullcontext():
            bus.open_buses(interface, {}, bitrate, message_ids, preserve_timestamps)
        asked[interface] = preserve_timestamps
        return bus.open_buses("virtual", channels, bitrate, message_ids)

    monkeypatch.setattr(fake_hardware, "open_buses", recording_open_buses)
    for interface in ("socketcan", "virtual", "unix"):
        with RosGraph([FakeHardware], per_node={"fake_hardware": {"can_interface": interface}}) as g:
            assert g.nodes["fake_hardware"].is_active
    assert asked == {"socketcan": False, "virtual": True, "unix": True}


def test_slip_window_drift_only_inside_and_reported(mecanum, robot_layout) -> None:
    start, end = 2.0, 3.0          # s of plant time: the wheels are up to speed by then
    with RosGraph([FakeHardware, WheelOdometry], {"slip_windows": [start, end], "slip_ratio": [0.8] * 4}) as g:
        record_state_topics(g)
        fake = g.nodes["fake_hardware"]
        g.wait_for(lambda: g.probe.latest(ODOM) is not None, 5.0, "first /odom")
        errors: dict[str, list[float]] = {"before": [], "inside": [], "after": []}
        reports: dict[str, list[bool]] = {"before": [], "inside": [], "after": []}
        odometry_at: dict[float, float] = {}      # odometry's x when the window opens and closes
        with BusDriver(g.channels["wheel_bus_channel"], robot_layout.on_bus("wheels"),
                       wheel_twist_tracker(mecanum, lambda t: np.array([0.4, 0.0, 0.0]))):
            while fake.plant.state.time < end + 1.0:
                time.sleep(0.05)
                t = fake.plant.state.time
                for edge in (start, end):
                    if t >= edge and edge not in odometry_at:
                        odometry_at[edge] = planar_pose(g.probe.latest(ODOM))[0]
                if min(abs(t - start), abs(t - end)) < 0.1:
                    continue                  # too close to a window edge to say which side the sample is on
                phase = "before" if t < start else "inside" if t < end else "after"
                errors[phase].append(aligned_error(g))
                status = [s for _, a in reversed(g.probe.messages[DIAG][-10:]) for s in a.status
                          if s.name == "fake_hardware: plant"][:1]
                if status:
                    reports[phase].append(status[0].level == DiagnosticStatus.WARN
                                          and diagnostics.value(status[0], "slip_active") == "True")
        assert max(errors["before"]) < 0.01
        # Eq. 14-16: in the window the platform makes 20 % of what the wheels (and so the odometry) say, so the
        # odometry runs ahead by 0.8 of the distance it counted there.
        expected = 0.8 * (odometry_at[end] - odometry_at[start])
        drift = np.mean(errors["after"][-5:])
        assert expected > 0.1, f"the wheels barely turned in the window ({expected / 0.8:.3f} m)"
        assert drift == pytest.approx(expected, rel=0.25), (drift, expected)
        assert max(errors["after"]) - min(errors["after"][2:]) < 0.03, "drift must not grow outside the window"
        assert any(reports["inside"]) and not any(reports["before"][:-1])


def test_joint_states_match_the_true_arm(robot_layout, robot_config, arm_dynamics) -> None:
    # No payload: the nominal model's gravity compensation is then exact and only the nudge moves the arm.
    with RosGraph([FakeHardware, ArmJointState], {"payload_mass": 0.0}) as g:
        record_state_topics(g)
        fake = g.nodes["fake_hardware"]
        g.wait_for(lambda: g.probe.latest("/joint_states") is not None, 5.0, "first /joint_states")
        msg = g.probe.latest("/joint_states")
        assert tuple(msg.name) == robot_config.arm.joint_names
        np.testing.assert_allclose(msg.position, fake.plant.state.q, atol=1e-6)   # braked: held where put
        nudge = np.array([0.0, 0.0, 0.0, 0.5, 0.0, -0.3])

        def gravity_and_nudge(t, sample):   # nominal gravity compensation keeps the motion gentle
            q = robot_config.arm.home_posture if sample is None else sample.position
            return arm_dynamics.gravity(q) + nudge

        with BusDriver(g.channels["arm_bus_channel"], robot_layout.on_bus("arm"), gravity_and_nudge):
            time.sleep(1.0)
            msg = g.probe.latest("/joint_states")
            lag = 0.05 * np.abs(fake.plant.state.q_dot) + 1e-4
            assert np.all(np.abs(np.array(msg.position) - fake.plant.state.q) <= lag)
            # Effort by the nominal Eq. 38 (drives.yaml) from the drives' current. The fake's drives follow
            # their true Eq. 38, K_true = s K and B_true = B + e, so the current i = (tau - B_true) / K_true
            # reads back as K i + B = (tau - B - e) / s + B: the errors identify --payload-bag recovers.
            scale = np.array(fake.get_parameter("torque_constant_scale").value)[4:]
            offset_error = np.array(fake.get_parameter("torque_offset_error").value)[4:]
            offset = np.array([d.torque_offset for d in robot_layout.on_bus("arm")])
            assert np.abs(offset_error).max() > 0.1, "the fake's drives have Eq. 38 errors to read back"
            expected = (fake.applied_torques()[4:] - offset - offset_error) / scale + offset
            np.testing.assert_allclose(msg.effort, expected, atol=0.1)
        # Powered with these torques the brakes are off and the arm sags; idle again, the brakes hold it.
        time.sleep(0.1)
        held = np.array(g.probe.latest("/joint_states").position)
        assert np.abs(held - robot_config.arm.home_posture).max() > 0.05
        time.sleep(0.3)
        np.testing.assert_allclose(g.probe.latest("/joint_states").position, held, atol=1e-6)


def node_level(g: RosGraph, name_prefix: str) -> int | None:
    for arr in reversed([m for _, m in g.probe.messages[DIAG][-20:]]):
        for s in arr.status:
            if s.name.startswith(name_prefix):
                return s.level[0] if isinstance(s.level, bytes) else s.level
    return None


def test_stale_feedback_reported_and_recovered() -> None:
    params = {"stale_timeout": 0.05, "diagnostics_rate": 20.0}
    with RosGraph([FakeHardware, WheelOdometry, ArmJointState], params) as g:
        record_state_topics(g)
        # Fresh is OK, or WARN when this machine misses the loop rate (the level also says that): not STALE.
        fresh, stale = (DiagnosticStatus.OK[0], DiagnosticStatus.WARN[0]), DiagnosticStatus.STALE[0]
        for node in ("wheel_odometry", "arm_joint_state"):
            g.wait_for(lambda n=node: node_level(g, n) in fresh, 5.0, f"{node} fresh")
        g.probe.call(SetBool, "/fake_hardware/set_feedback_enabled", SetBool.Request(data=False))
        t_cut = time.monotonic()
        for node in ("wheel_odometry", "arm_joint_state"):
            g.wait_for(lambda n=node: node_level(g, n) == stale, 1.0, f"{node} STALE")
        assert time.monotonic() - t_cut < 0.5
        time.sleep(0.2)
        assert not g.probe.since(ODOM, time.monotonic() - 0.1), "no /odom while stale"
        g.probe.call(SetBool, "/fake_hardware/set_feedback_enabled", SetBool.Request(data=True))
        for node in ("wheel_odometry", "arm_joint_state"):
            g.wait_for(lambda n=node: node_level(g, n) in fresh, 2.0, f"{node} fresh again")
        g.wait_for(lambda: bool(g.probe.since(ODOM, time.monotonic() - 0.1)), 1.0, "/odom again")


def test_malformed_frames_are_counted_not_fatal_and_reset_works() -> None:
    with RosGraph([FakeHardware, WheelOdometry], {"diagnostics_rate": 20.0}) as g:
        record_state_topics(g)
        g.wait_for(lambda: g.probe.latest(ODOM) is not None, 5.0, "first /odom")
        bus = can.Bus(interface="virtual", channel=g.channels["wheel_bus_channel"])
        try:
            bus.send(can.Message(arbitration_id=0x009, data=bytes(3), is_extended_id=False))     # short
            bus.send(can.Message(arbitration_id=0x01F, data=bytes(8), is_extended_id=False))     # not feedback
            bus.send(can.Message(arbitration_id=0x129, data=bytes(8), is_extended_id=False))     # node 9: not ours
            bus.send(can.Message(arbitration_id=0x009, data=b"\x00\x00\xc0\x7f" + bytes(4),      # NaN position
                                 is_extended_id=False))
        finally:
            bus.shutdown()

        def counted() -> bool:
            arr = g.probe.latest(DIAG)
            values = {kv.key: kv.value for a in [arr] if a for s in a.status
                      if s.name.startswith("wheel_odometry") for kv in s.values}
            return all(values.get(f"rejected_{r}") == "1" for r in ("wrong_length", "unknown_node", "non_finite"))
        g.wait_for(counted, 2.0, "rejected frames counted by reason")
        # A message id that is no feedback never reaches the node: its bus filters it out.
        assert "rejected_unknown_message" not in {kv.key for s in g.probe.latest(DIAG).status
                                                   if s.name.startswith("wheel_odometry") for kv in s.values}
        count = len(g.probe.messages[ODOM])
        g.wait_for(lambda: len(g.probe.messages[ODOM]) > count + 10, 2.0, "/odom keeps coming")
        response = g.probe.call(Trigger, "/wheel_odometry/reset", Trigger.Request())
        assert response.success


def test_a_drive_answers_get_error_on_the_bus(robot_layout) -> None:
    """A host's Get_Error request (RTR, as ODrive's Arduino library sends it) gets the drive's answer on the
    bus: active errors and disarm reason, here the Estop the same host sent before."""
    from mobmanip_ros.hardware.protocol import AXIS_ERROR_ESTOP_REQUESTED, CanSimpleCodec, ErrorStatus, MessageId
    codec = CanSimpleCodec()
    elbow = [d for d in robot_layout.on_bus("arm") if d.joint == "elbow_joint"][0]
    with RosGraph([FakeHardware], {"payload_mass": 0.0}) as g:
        bus = can.Bus(interface="virtual", channel=g.channels["arm_bus_channel"])
        try:
            bus.send(can.Message(arbitration_id=codec.encode_estop(elbow.node_id)[0], data=b"", is_extended_id=False))
            time.sleep(0.1)
            bus.send(can.Message(arbitration_id=(elbow.node_id << 5) | MessageId.GET_ERROR, is_remote_frame=True,
                                 dlc=8, is_extended_id=False))
            deadline, answer = time.monotonic() + 2.0, None
            while answer is None and time.monotonic() < deadline:
                msg = bus.recv(0.1)
                if msg is not None and msg.arbitration_id == (elbow.node_id << 5) | MessageId.GET_ERROR \
                        and not msg.is_remote_frame:
                    answer = codec.decode(msg.arbitration_id, bytes(msg.data))
        finally:
            bus.shutdown()
    assert isinstance(answer, ErrorStatus), answer
    assert answer.node_id == elbow.node_id and answer.active_errors & AXIS_ERROR_ESTOP_REQUESTED


def test_an_over_current_command_trips_a_drive_that_then_refuses_to_re_arm_until_cleared(robot_layout) -> None:
    """fake_hardware's drives (issue 12 item 4): a torque command needing more than current_hard_max trips the
    axis (CURRENT_LIMIT_VIOLATION, latched), a closed-loop request is refused while latched, and Clear_Errors
    lets it re-arm."""
    from mobmanip_ros.hardware.protocol import (
        AXIS_ERROR_CURRENT_LIMIT_VIOLATION,
        AxisState,
        CanSimpleCodec,
        ControlMode,
    )
    codec = CanSimpleCodec()
    shoulder = robot_layout.on_bus("arm")[0]
    limit = 2.0                                             # A
    with RosGraph([FakeHardware], {"payload_mass": 0.0, "current_hard_max": [limit] * 10}) as g:
        axis = g.nodes["fake_hardware"]._axes[4]           # noqa: SLF001 - the shoulder's drive
        bus = can.Bus(interface="virtual", channel=g.channels["arm_bus_channel"])

        def send(*frames) -> None:
            for can_id, data in frames:
                bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

        def arm_it() -> None:
            send(codec.encode_controller_mode(shoulder.node_id, ControlMode.TORQUE_CONTROL),
                 codec.encode_axis_state(shoulder.node_id, AxisState.CLOSED_LOOP_CONTROL))
        try:
            arm_it()
            g.wait_for(lambda: axis.powered, 1.0, "the shoulder armed")
            within = 0.5 * limit * shoulder.torque_constant       # N m at the joint: half the current limit
            send(codec.encode_torque(shoulder.node_id, shoulder.motor_torque(within)))
            time.sleep(0.05)
            assert axis.powered and not axis.error
            send(codec.encode_torque(shoulder.node_id, shoulder.motor_torque(3.0 * within)))   # 1.5 x the limit
            g.wait_for(lambda: not axis.powered, 1.0, "the shoulder tripped")
            assert axis.error & AXIS_ERROR_CURRENT_LIMIT_VIOLATION
            arm_it()
            time.sleep(0.1)
            assert not axis.powered, "a latched error refuses closed loop"
            send(codec.encode_clear_errors(shoulder.node_id))
            arm_it()
            g.wait_for(lambda: axis.powered, 1.0, "re-armed after Clear_Errors")
        finally:
            bus.shutdown()
