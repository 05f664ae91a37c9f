"""Host side of one bus: decode feedback frames into joint units and track freshness and errors.

Thread-safe: python-can's notifier thread feeds frames while a ROS timer reads
the counters. A sample is complete when every drive on the bus has sent a new
encoder estimate since the last sample was taken.

Plausibility (issue 10, item 6): with per-drive joint velocity limits, an
encoder estimate is rejected when its velocity exceeds ``plausibility_factor``
times the limit (``implausible_velocity``) or its position moved from the
drive's last accepted position by more than the limit allows in the time
between the two frames (``implausible_jump``). A drive whose position really
re-zeroes (a reboot) is re-baselined after ``REBASELINE_FRAMES`` mutually
consistent frames, and the sample marks it so odometry does not integrate the jump.
"""
from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.hardware.drives import DriveSpec
from mobmanip_ros.hardware.protocol import CanSimpleCodec, EncoderEstimate, Heartbeat, IqFeedback, Rejected

PLAUSIBILITY_FACTOR = 1.5
"""Feedback beyond this multiple of a joint's velocity limit is not physical (issue 10)."""
POSITION_MARGIN = 0.01
"""rad: allowance for encoder noise in the jump check (~13 counts of an 8192 CPR encoder at 1:1)."""
DEFAULT_FEEDBACK_PERIOD = 1.0 / 250.0
"""s: one feedback period at the default control_rate (250 Hz)."""
REBASELINE_FRAMES = 5
"""Consecutive, mutually consistent jumped frames after which a drive is re-baselined.

Five, because: random or corrupted frames are mutually consistent by chance with
vanishing probability (each must land within ~0.2 rad of the previous one), so a
burst of up to four bad frames is dropped rather than adopted; and at 250 Hz five
frames take 20 ms, less than the default stale_timeout (50 ms), so a drive that
really re-zeroed comes back before its node reports it STALE.
"""


def joint_velocity_limits(robot: RobotConfig, drives: Sequence[DriveSpec]) -> list[float]:
    """Per drive, its joint's velocity limit (rad/s): robot.platform.wheel_velocity_limit for wheels,
    robot.arm.velocity_limit for arm joints (config/robot.yaml)."""
    arm = dict(zip(robot.arm.joint_names, robot.arm.velocity_limit, strict=True))
    wheels = set(robot.platform.wheel_names)
    return [robot.platform.wheel_velocity_limit if d.joint in wheels else float(arm[d.joint]) for d in drives]


@dataclass
class DriveFeedback:
    """Latest feedback of one drive, in joint units."""

    position: float = float("nan")     # rad
    velocity: float = float("nan")     # rad/s
    effort: float = float("nan")       # N*m, from current by Eq. 38
    encoder_stamp: float = float("nan")
    axis_state: int = 0
    axis_error: int = 0
    heartbeat_stamp: float = float("nan")   # s, timestamp of the drive's last heartbeat
    latched_error: int = 0             # every axis error bit a heartbeat reported since ``clear_latched_errors``
    fresh: bool = False
    rebaselined: bool = False          # position re-baselined since the last sample
    jump_position: float = float("nan")     # rad, newest frame that jumped from the accepted position
    jump_stamp: float = float("nan")
    jump_count: int = 0                # consecutive mutually consistent jumped frames


@dataclass(frozen=True)
class JointSample:
    """One complete sample of every drive on a bus (arrays in the bus's actuator order)."""

    stamp: float              # s, newest encoder frame timestamp in the sample
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    rebaselined: np.ndarray   # bool: the drive's position was re-baselined; its increment is unknown


@dataclass
class BusHealth:
    frames: int = 0
    rejected: Counter = field(default_factory=Counter)
    ignored: int = 0          # valid frames not meant for this consumer (commands, other nodes)
    rebaselined: Counter = field(default_factory=Counter)   # joint -> times its position was re-baselined


class FeedbackTracker:
    """Decode CAN Simple feedback for the drives of one bus.

    ``velocity_limits``: per drive joint velocity limit (rad/s) enabling the plausibility checks;
    ``feedback_period``: the drives' feedback period (s), the least time the jump check allows between frames.
    """

    def __init__(self, drives: tuple[DriveSpec, ...], codec: CanSimpleCodec,
                 velocity_limits: Sequence[float] | None = None, *,
                 plausibility_factor: float = PLAUSIBILITY_FACTOR,
                 feedback_period: float = DEFAULT_FEEDBACK_PERIOD,
                 position_margin: float = POSITION_MARGIN) -> None:
        if velocity_limits is not None and (len(velocity_limits) != len(drives)
                                            or not all(0 < v < math.inf for v in velocity_limits)):
            raise ValueError(f"velocity_limits: expected {len(drives)} positive finite values, got {velocity_limits}")
        if not (plausibility_factor >= 1 and feedback_period > 0 and position_margin >= 0):
            raise ValueError("plausibility_factor must be >= 1, feedback_period > 0, position_margin >= 0")
        self.drives = drives
        self._codec = codec
        self._index = {d.node_id: i for i, d in enumerate(drives)}
        self._state = [DriveFeedback() for _ in drives]
        self._health = BusHealth()
        self._lock = threading.Lock()
        self._max_velocity = (None if velocity_limits is None
                              else [plausibility_factor * float(v) for v in velocity_limits])
        self._period = feedback_period
        self._margin = position_margin
        self._latch_after = float("-inf")

    def ingest(self, can_id: int, data: bytes, stamp: float, *, is_extended: bool = False,
               is_remote: bool = False, is_error_frame: bool = False) -> bool:
        """Take one frame; True when it completed a sample of every drive.

        Error frames (socketcan delivers them by default; their id is an error class, not a
        CAN Simple id) and RTR frames carry no feedback: counted by reason, never decoded (issue 10).
        """
        if is_error_frame or is_remote:
            with self._lock:
                self._health.frames += 1
                self._health.rejected["error_frame" if is_error_frame else "remote_frame"] += 1
            return False
        decoded = self._codec.decode(can_id, data, is_extended=is_extended)
        with self._lock:
            self._health.frames += 1
            if isinstance(decoded, Rejected):
                self._health.rejected[decoded.reason] += 1
                return False
            i = self._index.get(decoded.node_id)
            if i is None:
                self._health.rejected["unknown_node"] += 1
                return False
            drive, state = self.drives[i], self._state[i]
            if isinstance(decoded, EncoderEstimate):
                position = drive.joint_position(decoded.position)
                velocity = drive.joint_velocity(decoded.velocity)
                reason = self._implausible(i, position, velocity, stamp)
                if reason is not None:
                    self._health.rejected[reason] += 1
                    return False
                state.position, state.velocity, state.encoder_stamp = position, velocity, stamp
                state.fresh = True
                return all(s.fresh for s in self._state)
            if isinstance(decoded, IqFeedback):
                state.effort = drive.torque_from_current(decoded.measured)
            elif isinstance(decoded, Heartbeat):
                state.axis_state, state.axis_error = decoded.axis_state, decoded.axis_error
                state.heartbeat_stamp = stamp
                if stamp > self._latch_after:
                    state.latched_error |= decoded.axis_error
            else:
                self._health.ignored += 1
            return False

    def _reachable(self, i: int, from_position: float, from_stamp: float, position: float, stamp: float) -> bool:
        """Could drive ``i`` move from one position to the other between the stamps within its bound?
        The elapsed time is at least one feedback period, so stamp jitter cannot shrink the bound."""
        elapsed = stamp - from_stamp
        if not elapsed >= self._period:     # also NaN stamps
            elapsed = self._period
        return abs(position - from_position) <= self._max_velocity[i] * elapsed + self._margin

    def _implausible(self, i: int, position: float, velocity: float, stamp: float) -> str | None:
        """Rejection reason of an encoder estimate, or None to accept it (lock held). A jumped frame
        that follows REBASELINE_FRAMES - 1 consistent jumped frames re-baselines the drive."""
        if self._max_velocity is None:
            return None
        if abs(velocity) > self._max_velocity[i]:
            return "implausible_velocity"
        state = self._state[i]
        if math.isnan(state.position) or self._reachable(i, state.position, state.encoder_stamp, position, stamp):
            state.jump_count = 0
            return None
        if state.jump_count and self._reachable(i, state.jump_position, state.jump_stamp, position, stamp):
            state.jump_count += 1
        else:
            state.jump_count = 1
        state.jump_position, state.jump_stamp = position, stamp
        if state.jump_count < REBASELINE_FRAMES:
            return "implausible_jump"
        state.jump_count = 0
        state.rebaselined = True
        self._health.rebaselined[self.drives[i].joint] += 1
        return None

    def take_sample(self) -> JointSample:
        """The latest values of every drive; marks them consumed."""
        with self._lock:
            sample = JointSample(
                stamp=max(s.encoder_stamp for s in self._state),
                position=np.array([s.position for s in self._state]),
                velocity=np.array([s.velocity for s in self._state]),
                effort=np.array([s.effort for s in self._state]),
                rebaselined=np.array([s.rebaselined for s in self._state]),
            )
            for s in self._state:
                s.fresh = s.rebaselined = False
            return sample

    def stale_drives(self, now: float, timeout: float) -> list[str]:
        """Joints whose last encoder frame is older than ``timeout`` s (or never came)."""
        with self._lock:
            return [d.joint for d, s in zip(self.drives, self._state, strict=True)
                    if not now - s.encoder_stamp <= timeout]

    def drive_faults(self) -> list[str]:
        """Joints whose last heartbeat reported an axis error."""
        with self._lock:
            return [f"{d.joint}: axis_error=0x{s.axis_error:x}" for d, s in zip(self.drives, self._state, strict=True)
                    if s.axis_error]

    def axis_status(self) -> list[tuple[str, int, int, float]]:
        """Per drive (joint, axis_state, axis_error, heartbeat_stamp s) from its last heartbeat."""
        with self._lock:
            return [(d.joint, s.axis_state, s.axis_error, s.heartbeat_stamp)
                    for d, s in zip(self.drives, self._state, strict=True)]

    def latched_errors(self) -> list[int]:
        """Per drive, every axis error bit its heartbeats reported since ``clear_latched_errors``: a drive's next
        heartbeat cannot hide an error that one before it carried."""
        with self._lock:
            return [s.latched_error for s in self._state]

    def clear_latched_errors(self, after: float) -> None:
        """Forget the latched errors; heartbeats stamped up to ``after`` (s; one already on its way when the drive
        took Clear_Errors still carries the old error) latch nothing."""
        with self._lock:
            self._latch_after = after
            for s in self._state:
                s.latched_error = 0

    def health(self) -> BusHealth:
        with self._lock:
            return BusHealth(self._health.frames, Counter(self._health.rejected), self._health.ignored,
                             Counter(self._health.rebaselined))
