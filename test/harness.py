"""Test-only helpers on top of ``mobmanip_ros.ros.graph``: a stand-in controller on a virtual bus."""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import can
import numpy as np

from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.hardware.feedback import FeedbackTracker, JointSample
from mobmanip_ros.hardware.protocol import AxisState, CanSimpleCodec
from mobmanip_ros.ros.graph import RosGraph

__all__ = ["BusDriver", "RosGraph", "wheel_twist_tracker"]


class BusDriver:
    """Test stand-in for a controller on one virtual bus: enables the drives, then sends
    ``control(t, sample)`` joint torques every period from its own thread (sample: latest feedback or None)."""

    def __init__(self, channel: str, drives: tuple, control: Callable[[float, JointSample | None], np.ndarray],
                 rate: float = 250.0) -> None:
        self.codec = CanSimpleCodec()
        self.drives = drives
        self.tracker = FeedbackTracker(drives, self.codec)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.control, self.period = control, 1.0 / rate
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def send(self, frame: tuple[int, bytes]) -> None:
        self.bus.send(can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False))

    def __enter__(self) -> BusDriver:
        for d in self.drives:
            self.send(self.codec.encode_controller_mode(d.node_id))
            self.send(self.codec.encode_axis_state(d.node_id, AxisState.CLOSED_LOOP_CONTROL))
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def _run(self) -> None:
        sample = None
        next_tick = time.monotonic()
        while not self._stop.is_set():
            while (msg := self.bus.recv(timeout=0.0)) is not None:
                if self.tracker.ingest(msg.arbitration_id, bytes(msg.data), msg.timestamp):
                    sample = self.tracker.take_sample()
            torques = self.control(time.monotonic() - self.t0, sample)
            for d, torque in zip(self.drives, torques, strict=True):
                self.send(self.codec.encode_torque(d.node_id, d.motor_torque(float(torque))))
            next_tick += self.period
            time.sleep(max(0.0, next_tick - time.monotonic()))

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for d in self.drives:
            self.send(self.codec.encode_axis_state(d.node_id, AxisState.IDLE))
        self.bus.shutdown()


def wheel_twist_tracker(mecanum: MecanumKinematics, twist_of_time: Callable[[float], np.ndarray],
                        gain: float = 3.0) -> Callable[[float, JointSample | None], np.ndarray]:
    """A wheel-rate P controller following a body-twist profile (for BusDriver on the wheel bus)."""
    def control(t: float, sample: JointSample | None) -> np.ndarray:
        rates = np.zeros(4) if sample is None else sample.velocity
        return gain * (mecanum.wheel_rates(twist_of_time(t)) - rates)
    return control
