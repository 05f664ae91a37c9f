"""Host side of one bus: decode feedback frames into joint units and track freshness and errors.

Thread-safe: python-can's notifier thread feeds frames while a ROS timer reads
the counters. A sample is complete when every drive on the bus has sent a new
encoder estimate since the last sample was taken.
"""
from __future__ import annotations

import threading
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from mobmanip_ros.hardware.drives import DriveSpec
from mobmanip_ros.hardware.protocol import CanSimpleCodec, EncoderEstimate, Heartbeat, IqFeedback, Rejected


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
    fresh: bool = False


@dataclass(frozen=True)
class JointSample:
    """One complete sample of every drive on a bus (arrays in the bus's actuator order)."""

    stamp: float              # s, newest encoder frame timestamp in the sample
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass
class BusHealth:
    frames: int = 0
    rejected: Counter = field(default_factory=Counter)
    ignored: int = 0          # valid frames not meant for this consumer (commands, other nodes)


class FeedbackTracker:
    """Decode CAN Simple feedback for the drives of one bus."""

    def __init__(self, drives: tuple[DriveSpec, ...], codec: CanSimpleCodec) -> None:
        self.drives = drives
        self._codec = codec
        self._index = {d.node_id: i for i, d in enumerate(drives)}
        self._state = [DriveFeedback() for _ in drives]
        self._health = BusHealth()
        self._lock = threading.Lock()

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
                state.position = drive.joint_position(decoded.position)
                state.velocity = drive.joint_velocity(decoded.velocity)
                state.encoder_stamp = stamp
                state.fresh = True
                return all(s.fresh for s in self._state)
            if isinstance(decoded, IqFeedback):
                state.effort = drive.torque_from_current(decoded.measured)
            elif isinstance(decoded, Heartbeat):
                state.axis_state, state.axis_error = decoded.axis_state, decoded.axis_error
                state.heartbeat_stamp = stamp
            else:
                self._health.ignored += 1
            return False

    def take_sample(self) -> JointSample:
        """The latest values of every drive; marks them consumed."""
        with self._lock:
            for s in self._state:
                s.fresh = False
            return JointSample(
                stamp=max(s.encoder_stamp for s in self._state),
                position=np.array([s.position for s in self._state]),
                velocity=np.array([s.velocity for s in self._state]),
                effort=np.array([s.effort for s in self._state]),
            )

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

    def health(self) -> BusHealth:
        with self._lock:
            return BusHealth(self._health.frames, Counter(self._health.rejected), self._health.ignored)
