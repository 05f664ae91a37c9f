"""Messages the 250 Hz streams publish, read back as a subscriber gets them (rclpy's CDR serialization, the
bytes DDS carries), and the stamp arithmetic against integer nanoseconds."""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.ros import conversions


def on_the_wire(msg):
    """What a subscriber deserializes from ``msg``'s bytes."""
    return deserialize_message(serialize_message(msg), type(msg))


def exact_nanoseconds(seconds: float) -> int:
    """The nearest integer nanosecond to the float's exact value (Fraction: no rounding on the way)."""
    return round(Fraction(seconds) * 10**9)


@pytest.mark.parametrize("seconds", [0.0, 1.5, 5.9999999999, 5.9999999996, 1_766_000_000.25, 1e-10, 0.9999999995001])
def test_stamp_from_seconds_is_the_nearest_nanosecond_and_carries_into_the_second(seconds: float) -> None:
    stamp = conversions.stamp_from_seconds(seconds)
    assert 0 <= stamp.nanosec < 10**9
    assert stamp.sec * 10**9 + stamp.nanosec == pytest.approx(exact_nanoseconds(seconds), abs=1)


def test_a_stamp_a_fraction_of_a_nanosecond_before_a_second_is_that_second() -> None:
    """5.9999999999 s is 6 s to the nanosecond: not 5 s (a nanosecond count of 10^9 wrapped to 0 without
    carrying, one whole second early)."""
    stamp = conversions.stamp_from_seconds(5.9999999999)
    assert (stamp.sec, stamp.nanosec) == (6, 0)


def test_seconds_survive_the_round_trip_to_a_nanosecond() -> None:
    rng = np.random.default_rng(7)
    for seconds in rng.uniform(0, 2e9, 200):
        back = conversions.seconds_from_stamp(conversions.stamp_from_seconds(float(seconds)))
        assert abs(back - seconds) <= 1e-9 + 4 * math.ulp(seconds)


def test_a_joint_state_stream_sends_each_sample_and_none_of_the_one_before() -> None:
    names = ("a", "b", "c")
    stream = conversions.JointStateStream(names)
    first = on_the_wire(stream.message(conversions.stamp_from_seconds(1.0), [1.0, 2.0, 3.0], [4, 5, 6],
                                       np.array([7.0, 8.0, 9.0])))
    second = on_the_wire(stream.message(conversions.stamp_from_seconds(2.25), np.array([-1.0, 0.5, 1e300]),
                                        [0.0, 0.0, 0.0]))
    assert isinstance(first, JointState) and list(first.name) == list(second.name) == list(names)
    assert list(first.position) == [1.0, 2.0, 3.0] and list(first.velocity) == [4.0, 5.0, 6.0]
    assert list(first.effort) == [7.0, 8.0, 9.0]
    assert (second.header.stamp.sec, second.header.stamp.nanosec) == (2, 250_000_000)
    assert list(second.position) == [-1.0, 0.5, 1e300] and list(second.effort) == []


def test_an_odometry_stream_carries_pose_twist_and_its_covariances() -> None:
    stream = conversions.OdometryStream("odom", "base_link", [1e-4, 2e-4, 1e6, 1e6, 1e6, 1e-3],
                                        [3e-4, 4e-4, 1e6, 1e6, 1e6, 2e-3])
    for pose, twist in (([1.0, -2.0, 0.3], [0.1, 0.2, -0.4]), ([0.0, 0.5, -3.0], [0.0, 0.0, 0.0])):
        msg = on_the_wire(stream.message(conversions.stamp_from_seconds(3.0), np.array(pose), np.array(twist)))
        assert isinstance(msg, Odometry)
        assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
        np.testing.assert_allclose(conversions.planar_pose(msg), pose, atol=1e-12)
        np.testing.assert_allclose(conversions.planar_twist(msg), twist, atol=1e-12)
        q = msg.pose.pose.orientation
        assert (q.x, q.y) == (0.0, 0.0) and q.z ** 2 + q.w ** 2 == pytest.approx(1.0)
        pose_cov, twist_cov = np.reshape(msg.pose.covariance, (6, 6)), np.reshape(msg.twist.covariance, (6, 6))
        np.testing.assert_array_equal(np.diag(pose_cov), [1e-4, 2e-4, 1e6, 1e6, 1e6, 1e-3])
        np.testing.assert_array_equal(np.diag(twist_cov), [3e-4, 4e-4, 1e6, 1e6, 1e6, 2e-3])
        assert np.count_nonzero(pose_cov) == np.count_nonzero(twist_cov) == 6


@pytest.mark.parametrize("lead", [0.004, -0.0123456789, 0.0, -1e-10])
def test_a_reference_stream_sends_one_point_for_its_instant(lead: float) -> None:
    names = tuple(f"j{i}" for i in range(10))
    stream = conversions.ReferenceStream(names)
    stream.message(conversions.stamp_from_seconds(9.0), np.ones(10), np.ones(10), np.ones(10), 0.5)
    position, velocity = np.linspace(-1, 1, 10), np.arange(10.0)
    msg = on_the_wire(stream.message(conversions.stamp_from_seconds(10.0), position, velocity, -velocity, lead))
    assert isinstance(msg, JointTrajectory) and list(msg.joint_names) == list(names) and len(msg.points) == 1
    (arrays, stamp, back) = conversions.checked_reference(msg, names, 10.0, 1.0)
    np.testing.assert_array_equal(arrays[0], position)
    np.testing.assert_array_equal(arrays[1], velocity)
    np.testing.assert_array_equal(arrays[2], -velocity)
    assert stamp == 10.0 and back == pytest.approx(lead, abs=1e-9)
    assert 0 <= msg.points[0].time_from_start.nanosec < 10**9
