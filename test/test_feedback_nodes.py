"""The feedback nodes (wheel_odometry, arm_joint_state) under bad frames, from outside, on virtual buses:
error and RTR frames, absurd encoder values, a drive that re-zeroes, loop health (issue 10, items 5 and 6)."""
from __future__ import annotations

import threading
import time

import can
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from harness import BusDriver, RosGraph
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from mobmanip_ros.hardware.protocol import CanSimpleCodec
from mobmanip_ros.nodes.arm_joint_state import ArmJointState
from mobmanip_ros.nodes.fake_hardware import FakeHardware
from mobmanip_ros.nodes.wheel_odometry import WheelOdometry
from mobmanip_ros.ros import diagnostics
from mobmanip_ros.ros.conversions import planar_pose

pytestmark = pytest.mark.live

ODOM, TRUTH, DIAG = "/odom", "/fake_hardware/ground_truth/odom", "/diagnostics"
CODEC = CanSimpleCodec()
PERIOD = 1.0 / 250.0   # s, feedback period at the default control_rate


def record(g: RosGraph) -> None:
    g.probe.record(ODOM, Odometry)
    g.probe.record(TRUTH, Odometry)
    g.probe.record(DIAG, DiagnosticArray)
    g.probe.record("/joint_states", JointState)
    g.probe.record("/wheel_states", JointState)


def diag_values(g: RosGraph, node: str) -> dict[str, str]:
    """Key/values of ``node``'s newest status on /diagnostics."""
    for _, arr in reversed(g.probe.messages[DIAG]):
        for s in arr.status:
            if s.name.startswith(node):
                return {kv.key: kv.value for kv in s.values}
    return {}


def diag_status(g: RosGraph, node: str):
    for _, arr in reversed(g.probe.messages[DIAG]):
        for s in arr.status:
            if s.name.startswith(node):
                return s
    return None


def send(channel: str, *messages: can.Message) -> None:
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        for m in messages:
            bus.send(m)
    finally:
        bus.shutdown()


def frame(can_id: int, data: bytes, **flags) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, **flags)


def twist_speed(msg: Odometry) -> float:
    return float(np.hypot(msg.twist.twist.linear.x, msg.twist.twist.linear.y))


def test_error_and_rtr_frames_change_neither_odom_nor_joint_states(robot_layout) -> None:
    wheels, arm = robot_layout.on_bus("wheels"), robot_layout.on_bus("arm")
    with RosGraph([FakeHardware, WheelOdometry, ArmJointState], {"diagnostics_rate": 20.0, "payload_mass": 0.0}) as g:
        record(g)
        fake = g.nodes["fake_hardware"]
        g.wait_for(lambda: g.probe.latest(ODOM) is not None and g.probe.latest("/joint_states") is not None,
                   5.0, "first /odom and /joint_states")
        t_inject = time.monotonic()
        # Error classes that are encoder-estimate ids: 0x009 (wheel 0's) and 0x069 (wheel 3's), carrying a
        # plausible-looking position (0.3 rad off). Decoded, they would move the wheel by 0.3 rad and the
        # odometry by 6 mm (the one of the last drive on the bus completes the next sample with it).
        error_ids = [CODEC.encode_encoder_estimate(d.node_id, 0.0, 0.0)[0] for d in (wheels[0], wheels[-1])]
        assert error_ids == [0x009, 0x069]
        send(g.channels["wheel_bus_channel"],
             *[frame(i, CODEC.encode_encoder_estimate(i >> 5, 0.05, 0.0)[1], is_error_frame=True) for i in error_ids],
             frame(error_ids[0], b"", is_remote_frame=True, dlc=8))
        # On the arm: an error frame with wrist 1's Iq id (decoded: 28 N m), one with the last joint's encoder id,
        # and an RTR frame.
        wrist = arm[3]
        iq_id, iq_data = CODEC.encode_iq(wrist.node_id, 0.0, 28.0 / wrist.torque_constant)
        arm_id, arm_data = CODEC.encode_encoder_estimate(arm[-1].node_id, 0.05, 0.0)
        send(g.channels["arm_bus_channel"],
             frame(iq_id, iq_data, is_error_frame=True),
             frame(arm_id, arm_data, is_error_frame=True),
             frame(arm_id, b"", is_remote_frame=True, dlc=8))

        def counted(node: str) -> bool:
            v = diag_values(g, node)
            return v.get("rejected_error_frame") == "2" and v.get("rejected_remote_frame") == "1"
        g.wait_for(lambda: counted("wheel") and counted("arm"), 2.0, "error and RTR frames counted")
        g.wait_for(lambda: len(g.probe.since(ODOM, t_inject)) > 50 and len(g.probe.since("/joint_states", t_inject))
                   > 50, 3.0, "feedback to keep flowing (50 messages of each)")
        odoms, joints = g.probe.since(ODOM, t_inject), g.probe.since("/joint_states", t_inject)
        # The platform and the braked arm stand still: ground truth and the plant's state are the references.
        truth = planar_pose(g.probe.latest(TRUTH))
        for msg in odoms:
            np.testing.assert_allclose(planar_pose(msg), truth, atol=1e-6)
            assert twist_speed(msg) < 1e-6
        wheel_states = np.array([m.position for m in g.probe.since("/wheel_states", t_inject)])
        np.testing.assert_allclose(wheel_states, np.tile(fake.plant.state.wheel_angle, (len(wheel_states), 1)),
                                   atol=1e-6)
        for msg in joints:
            np.testing.assert_allclose(msg.position, fake.plant.state.q, atol=1e-6)
            np.testing.assert_allclose(msg.effort, fake.applied_torques()[4:], atol=1e-6)   # idle: no torque


def test_absurd_encoder_frames_are_rejected_and_odom_stays_physical(mecanum, robot_layout) -> None:
    last = robot_layout.on_bus("wheels")[-1]   # its frame would complete the next sample with the absurd value
    with RosGraph([FakeHardware, WheelOdometry], {"diagnostics_rate": 20.0}) as g:
        record(g)
        g.wait_for(lambda: g.probe.latest(ODOM) is not None, 5.0, "first /odom")
        # The drives' own velocity loops hold 0.4 m/s: a torque loop in this thread, held up on a loaded machine,
        # let a wheel spin up past the plausibility bound for real (2 genuine frames rejected in a CI run).
        rates = mecanum.wheel_rates(np.array([0.4, 0.0, 0.0]))
        with BusDriver(g.channels["wheel_bus_channel"], robot_layout.on_bus("wheels"),
                       lambda t, _: rates * min(1.0, t / 0.5), velocity_mode=True):
            time.sleep(1.0)
            # One frame at 1e6 turns (velocity plausible), one at the right place but 1e6 turns/s.
            angle = g.probe.latest("/wheel_states").position[-1]
            ignored = int(diag_values(g, "wheel_odometry")["ignored"])
            # ... and a host's torque command to that drive: the bus's filter keeps it from the tracker, which
            # would count it as ignored (a valid frame for another consumer).
            send(g.channels["wheel_bus_channel"],
                 frame(*CODEC.encode_encoder_estimate(last.node_id, 1e6, last.motor_turns(4.8))),
                 frame(*CODEC.encode_encoder_estimate(last.node_id, last.motor_turns(angle), 1e6)),
                 frame(*CODEC.encode_torque(last.node_id, 0.0)))
            time.sleep(1.0)
        time.sleep(0.3)
        values = diag_values(g, "wheel_odometry")
        assert values.get("rejected_implausible_jump") == "1", values
        assert values.get("rejected_implausible_velocity") == "1", values
        assert int(values["ignored"]) == ignored == 0, values
        truth = [m for _, m in g.probe.messages[TRUTH]]
        odoms = [m for _, m in g.probe.messages[ODOM]]
        fastest = max(twist_speed(m) for m in truth)
        assert fastest > 0.3, "the platform drove"
        # /odom's twist stays within what the platform really did (the driver's own tracker, without plausibility
        # checks, reacts to the absurd velocity with one cycle of full torque: the platform really yaws a little).
        assert max(twist_speed(m) for m in odoms) < fastest + 0.1
        turn = max(abs(m.twist.twist.angular.z) for m in truth)
        assert max(abs(m.twist.twist.angular.z) for m in odoms) < turn + 0.1
        path = float(np.linalg.norm(planar_pose(truth[-1])[:2] - planar_pose(truth[0])[:2]))
        error = float(np.linalg.norm(planar_pose(odoms[-1])[:2] - planar_pose(truth[-1])[:2]))
        assert error < 0.01 * path, f"odometry off by {error * 1e3:.1f} mm after {path:.2f} m"


class RezeroingWheels:
    """Four wheel drives played on a virtual bus: every wheel turns at ``rate`` rad/s (so the platform goes
    straight ahead at wheel_radius * rate, Eq. 1 with equal wheel rates) and wheel 0's drive re-zeroes its
    position at ``rezero_at`` s, as after a reboot."""

    def __init__(self, channel: str, drives: tuple, rate: float, duration: float, rezero_at: float) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.drives, self.rate = drives, rate
        self.frames, self.rezero_frame = int(duration / PERIOD), int(rezero_at / PERIOD)
        self.angles = np.zeros(4)   # true wheel angles of the last frame sent (rad)
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        next_tick = time.monotonic()
        for k in range(self.frames):
            self.angles = np.full(4, self.rate * k * PERIOD)
            reported = self.angles.copy()
            if k >= self.rezero_frame:
                reported[0] -= self.rate * self.rezero_frame * PERIOD
            for d, angle in zip(self.drives, reported, strict=True):
                can_id, data = CODEC.encode_encoder_estimate(d.node_id, d.motor_turns(angle), d.motor_turns(self.rate))
                self.bus.send(frame(can_id, data))
            next_tick += PERIOD
            time.sleep(max(0.0, next_tick - time.monotonic()))

    def __enter__(self) -> RezeroingWheels:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._thread.join(timeout=30.0)
        self.bus.shutdown()


def test_a_rezeroed_wheel_drive_is_rebaselined_without_a_jump_in_odom(robot_config, robot_layout) -> None:
    p = robot_config.platform
    rate, rezero_at = 8.0, 1.0            # rad/s; s: wheel 0 forgets 8 rad (0.165 m of odometry if integrated)
    with RosGraph([WheelOdometry], {"diagnostics_rate": 20.0}) as g:
        record(g)
        with RezeroingWheels(g.channels["wheel_bus_channel"], robot_layout.on_bus("wheels"), rate, 2.0,
                             rezero_at) as wheels:
            pass
        time.sleep(0.3)
        assert diag_values(g, "wheel_odometry").get(f"rebaselined_{p.wheel_names[0]}") == "1"
        # From the first sample the probe saw (its /wheel_states and /odom share the stamp) to the last frame.
        first = g.probe.messages["/wheel_states"][0][1]
        start = next(m for _, m in g.probe.messages[ODOM] if m.header.stamp == first.header.stamp)
        assert first.position[1] < rate * rezero_at / 2, "the probe saw the start of the drive"
        travelled = p.wheel_radius * (wheels.angles[1] - first.position[1])   # rolling without slip, straight
        pose = planar_pose(g.probe.latest(ODOM)) - planar_pose(start)
        # Wheel 0's motion while it was being re-baselined is lost: at most one stale_timeout (0.05 s) of it,
        # a quarter of the wheels' contribution (Eq. 1).
        lost = p.wheel_radius * rate * 0.05 / 4
        assert travelled > 1.0
        assert abs(pose[0] - travelled) < lost + 1e-3, (pose, travelled)
        assert abs(pose[1]) < lost + 1e-3
        assert abs(pose[2]) < lost / (p.half_wheelbase + p.half_track) + 1e-3
        np.testing.assert_allclose(g.probe.latest("/wheel_states").position[0],
                                   wheels.angles[0] - rate * rezero_at, atol=1e-3)   # the drive's new zero


def test_loop_health_in_the_feedback_nodes_diagnostics() -> None:
    # The drives answer at 100 Hz while the feedback nodes expect control_rate = 250 Hz: the loop misses its rate.
    per_node = {"fake_hardware": {"control_rate": 100.0}}
    with RosGraph([FakeHardware, WheelOdometry, ArmJointState], {"diagnostics_rate": 2.0}, per_node) as g:
        record(g)
        for node in ("wheel_odometry", "arm_joint_state"):
            g.wait_for(lambda n=node: diag_values(g, n).get("cycles", "0") != "0", 5.0, f"{node} loop figures")
        time.sleep(1.2)   # a full diagnostics window with feedback flowing
        for node in ("wheel_odometry", "arm_joint_state"):
            status, values = diag_status(g, node), diag_values(g, node)
            assert values["rate_hz"] == "250.0"
            assert float(values["achieved_rate_hz"]) == pytest.approx(100.0, rel=0.2), values
            assert int(values["cycles"]) > 0 and float(values["worst_gap_ms"]) >= 1e3 / 100.0 * 0.9
            assert status.level == diagnostics.WARN
            assert "loop at" in status.message and "of 250.0 Hz" in status.message, status.message


@pytest.mark.parametrize("name, value", [("initial_pose", [2e4, 0.0, 0.0]),
                                         ("pose_covariance_diagonal", [-1e-4, 1e-4, 1e6, 1e6, 1e6, 1e-3]),
                                         ("twist_covariance_diagonal", [1e-4, 1e-4, 1e6, 1e6, 1e6, 1e300])])
def test_wheel_odometry_refuses_float_lists_out_of_range(name, value) -> None:
    with pytest.raises(ValueError, match=name), RosGraph([WheelOdometry], {name: value}):
        pass
