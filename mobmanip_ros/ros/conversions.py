"""Arrays and poses <-> ROS messages (REP 103/105 frames, SI units)."""
from __future__ import annotations

import array
import functools
import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose, PoseStamped, Quaternion
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

NANOSECONDS = 1_000_000_000


def stamp_from_seconds(seconds: float) -> Time:
    """``seconds`` as a Time, to the nearest nanosecond (a fraction that rounds up to the next second carries into
    it). The whole seconds come off first: their difference is exact, where ``seconds * 1e9`` of a time since
    1970 would be rounded to 256 ns."""
    sec = math.floor(seconds)
    carry, nanosec = divmod(round((seconds - sec) * 1e9), NANOSECONDS)
    return Time(sec=sec + carry, nanosec=nanosec)


def float_array(values: Sequence[float] | np.ndarray | None) -> array.array:
    """``values`` as the ``array('d')`` a message's float64[] field holds: assigned as is, where a list is checked
    element by element by the field's setter (about 5 us of a 250 Hz stream's 9 us per JointState here)."""
    out = array.array("d")
    if values is not None:
        out.frombytes(np.asarray(values, dtype=np.float64).tobytes())
    return out


def seconds_from_stamp(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def pose_from_se3(transform: pin.SE3) -> Pose:
    pose = Pose()
    t = transform.translation
    pose.position.x, pose.position.y, pose.position.z = float(t[0]), float(t[1]), float(t[2])
    q = pin.Quaternion(transform.rotation)
    pose.orientation = Quaternion(x=float(q.x), y=float(q.y), z=float(q.z), w=float(q.w))
    return pose


def se3_from_pose(pose: Pose) -> pin.SE3:
    q = pose.orientation
    quat = pin.Quaternion(q.w, q.x, q.y, q.z)
    norm = quat.norm()
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError("orientation quaternion is zero or not finite")
    quat.normalize()
    return pin.SE3(quat.matrix(), np.array([pose.position.x, pose.position.y, pose.position.z]))


def pose_stamped(frame_id: str, stamp: Time, transform: pin.SE3) -> PoseStamped:
    msg = PoseStamped()
    msg.header.frame_id, msg.header.stamp = frame_id, stamp
    msg.pose = pose_from_se3(transform)
    return msg


class OdometryStream:
    """The Odometry of one planar stream: frames and covariances set once, the rest refilled by ``message`` (a
    250 Hz stream then builds no message; the one returned is overwritten by the next call)."""

    def __init__(self, frame_id: str, child_frame_id: str, pose_covariance: Sequence[float] | None = None,
                 twist_covariance: Sequence[float] | None = None) -> None:
        self._msg = Odometry()
        self._msg.header.frame_id, self._msg.child_frame_id = frame_id, child_frame_id
        if pose_covariance is not None:
            self._msg.pose.covariance = np.diag(pose_covariance).reshape(-1)
        if twist_covariance is not None:
            self._msg.twist.covariance = np.diag(twist_covariance).reshape(-1)

    def message(self, stamp: Time, pose: np.ndarray, twist: np.ndarray) -> Odometry:
        """Planar pose (x, y, yaw) in the frame and body twist (v_x, v_y, omega) in the child frame."""
        msg = self._msg
        msg.header.stamp = stamp
        msg.pose.pose.position.x, msg.pose.pose.position.y = float(pose[0]), float(pose[1])
        msg.pose.pose.orientation = yaw_quaternion(float(pose[2]))
        twist_msg = msg.twist.twist
        twist_msg.linear.x, twist_msg.linear.y, twist_msg.angular.z = float(twist[0]), float(twist[1]), float(twist[2])
        return msg


def odometry(frame_id: str, child_frame_id: str, stamp: Time, pose: np.ndarray, twist: np.ndarray,
             pose_covariance: list[float] | None = None, twist_covariance: list[float] | None = None) -> Odometry:
    """A new Odometry: planar pose (x, y, yaw) in ``frame_id`` and body twist (v_x, v_y, omega) in
    ``child_frame_id``."""
    return OdometryStream(frame_id, child_frame_id, pose_covariance, twist_covariance).message(stamp, pose, twist)


def planar_twist(msg: Odometry) -> np.ndarray:
    """(v_x, v_y, omega) of an Odometry twist (child frame: the platform's body)."""
    t = msg.twist.twist
    return np.array([t.linear.x, t.linear.y, t.angular.z])


def planar_pose(msg: Odometry) -> np.ndarray:
    """(x, y, yaw) of an Odometry pose."""
    q = msg.pose.pose.orientation
    yaw = math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))
    return np.array([msg.pose.pose.position.x, msg.pose.pose.position.y, yaw])


class JointStateStream:
    """The JointState of one stream of fixed joint names, refilled by ``message`` (the one returned is overwritten by
    the next call)."""

    def __init__(self, names: Sequence[str]) -> None:
        self._msg = JointState()
        self._msg.name = list(names)

    def message(self, stamp: Time, position=None, velocity=None, effort=None) -> JointState:
        msg = self._msg
        msg.header.stamp = stamp
        msg.position, msg.velocity, msg.effort = float_array(position), float_array(velocity), float_array(effort)
        return msg


def joint_state(stamp: Time, names: Sequence[str], position=None, velocity=None, effort=None) -> JointState:
    """A new JointState (a field left None is empty)."""
    return JointStateStream(names).message(stamp, position, velocity, effort)


class ReferenceStream:
    """One-point JointTrajectory references of fixed joint names, refilled by ``message`` (the one returned is
    overwritten by the next call)."""

    def __init__(self, names: Sequence[str]) -> None:
        self._msg = JointTrajectory()
        self._msg.joint_names = list(names)
        self._point = JointTrajectoryPoint()
        self._msg.points = [self._point]

    def message(self, stamp: Time, position, velocity, acceleration, time_from_start: float = 0.0) -> JointTrajectory:
        """The reference of every actuator at ``time_from_start`` s after ``stamp`` (negative: before it)."""
        self._msg.header.stamp = stamp
        point = self._point
        point.positions, point.velocities = float_array(position), float_array(velocity)
        point.accelerations = float_array(acceleration)
        sec, nanosec = divmod(round(1e9 * time_from_start), NANOSECONDS)
        point.time_from_start = Duration(sec=sec, nanosec=nanosec)
        return self._msg


def trajectory_point_reference(stamp: Time, names: Sequence[str], position, velocity, acceleration,
                               time_from_start: float = 0.0) -> JointTrajectory:
    """A new one-point JointTrajectory: ``ReferenceStream.message``."""
    return ReferenceStream(names).message(stamp, position, velocity, acceleration, time_from_start)


def seconds_from_duration(duration) -> float:
    """builtin_interfaces/Duration in s (``sec`` may be negative, ``nanosec`` adds to it)."""
    return duration.sec + duration.nanosec * 1e-9


MAX_NAMES = 256
"""Names in one message at most (a robot's joints are far fewer): bounds what the permutation cache keeps."""


@functools.lru_cache(maxsize=64)
def _permutation(msg_names: tuple[str, ...], wanted: tuple[str, ...]) -> np.ndarray | None:
    """Indices into ``msg_names`` of each of ``wanted`` (a name's last occurrence); None if one is missing.
    Cached: a stream's names repeat in every message (and the cache is bounded against one that does not)."""
    index = {n: i for i, n in enumerate(msg_names)}
    try:
        return np.array([index[n] for n in wanted], dtype=np.intp)
    except KeyError:
        return None


def ordered(msg_names, values, wanted: tuple[str, ...]) -> np.ndarray | None:
    """``values`` (named by ``msg_names``) in the order of ``wanted``; None if a name is missing or sizes differ."""
    if len(values) != len(msg_names) or len(msg_names) > MAX_NAMES:
        return None
    permutation = _permutation(tuple(msg_names), wanted)
    return None if permutation is None else np.asarray(values, dtype=float)[permutation]


def checked_reference(msg, names: tuple[str, ...], now: float, max_age: float
                      ) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], float, float]:
    """A one-point JointTrajectory reference as ((positions, velocities, accelerations) in ``names``' order, its
    stamp s, its point's time_from_start s); ``ValueError`` with the reason when it cannot be trusted: not one
    point, duplicate or missing joints, non-finite values, no stamp (its age is taken from it), stamped more than
    ``max_age`` ahead of ``now`` (the node's clock), or a point for an instant further than ``max_age`` from it."""
    if len(msg.points) != 1:
        raise ValueError(f"{len(msg.points)} points: this controller tracks one-point references streamed at its "
                         f"rate (task_arbitration's); send a motion as goals to task_arbitration instead "
                         f"(README: 'Multi-point trajectories')")
    if len(set(msg.joint_names)) != len(msg.joint_names):
        raise ValueError("duplicate joint names")
    point = msg.points[0]
    arrays = tuple(ordered(msg.joint_names, values, names)
                   for values in (point.positions, point.velocities, point.accelerations))
    if any(a is None or not np.isfinite(a).all() for a in arrays):
        raise ValueError("missing joints or non-finite values")
    stamp = seconds_from_stamp(msg.header.stamp)
    if stamp <= 0:
        raise ValueError("no header stamp (it is what the reference's age is taken from)")
    if stamp - now > max_age:
        raise ValueError(f"stamped {stamp - now:.3f} s in the future: the planner's clock and this one disagree")
    lead = seconds_from_duration(point.time_from_start)
    if abs(lead) > max_age:
        raise ValueError(f"time_from_start {lead:.3f} s: a point for an instant further than max_reference_age "
                         f"({max_age} s) from its stamp")
    return arrays, stamp, lead
