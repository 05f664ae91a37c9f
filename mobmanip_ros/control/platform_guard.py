"""A platform stop that needs no live controller (docs/safety.md, "When the controller stalls or dies").

ODrive firmware 0.6 can do one thing when its watchdog expires: disarm (IDLE, WATCHDOG_TIMER_EXPIRED), and an
unpowered hub motor coasts: 0.31-0.56 m from 0.4 m/s when the controller stalled or was killed. The guard is a
second, minimal host on the wheel bus. It watches the host's commands to the wheel drives and the drives'
own feedback; when the wheels are armed (their heartbeats say CLOSED_LOOP_CONTROL) and no host command has
reached them for ``silence`` s, it takes them over before their watchdog idles them: velocity control (the
drive's own loop, on its own encoder), then a ramp from the measured rates to rest at ``deceleration``, fed
every period, then IDLE. A live controller brakes by itself well before (its state goes stale after
max_state_age, 0.05 s, below the default silence), so the guard acts only when the controller cannot.

The controller sees the guard's Set_Controller_Mode frames on the bus and latches a fault (a second host
commanded its drives): activate, with its Clear_Errors, is the explicit way back, and the guard stands down
when it sees a Clear_Errors or a closed-loop request, without idling what the host arms. Whether a wheel is
armed comes from the host's own requests (closed loop, IDLE, Estop) and from heartbeats once a request has
settled. The arm is left to its drives' watchdog: it idles them onto their brakes.
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mobmanip_ros.hardware.drives import DriveSpec
from mobmanip_ros.hardware.protocol import (
    AxisState,
    AxisStateRequest,
    CanSimpleCodec,
    ControlMode,
    EncoderEstimate,
    Heartbeat,
    MessageId,
    split_arbitration_id,
)

HOST_COMMANDS = frozenset((MessageId.SET_INPUT_TORQUE, MessageId.SET_INPUT_VEL, MessageId.SET_AXIS_STATE,
                           MessageId.SET_CONTROLLER_MODE, MessageId.CLEAR_ERRORS, MessageId.ESTOP))
"""What counts as the host commanding the wheels (and feeds their watchdog)."""
SETTLE = 0.2
"""s the wheels are held at zero speed after the ramp, before IDLE."""
HEARTBEAT_SETTLE = 0.15
"""s after a host's axis-state request before a heartbeat speaks for the drive (1.5 heartbeat periods)."""
FEEDBACK_GAP = 0.02
"""s between two of the drives' encoder frames beyond which their feedback had stopped: the guard acts only
while the drives are heard (then a silent host is the host's fault) and gives the host ``silence`` from the
feedback's return (a whole computer that stalled, the drives' fake included, is not a dead controller)."""
WATCHING, STOPPING, STOPPED = "watching", "stopping", "stopped"


class PlatformGuard:
    """The guard of the wheel drives ``drives``; times are s on the clock the feedback is stamped with."""

    def __init__(self, drives: Sequence[DriveSpec], silence: float, deceleration: float,
                 codec: CanSimpleCodec | None = None) -> None:
        if not (silence > 0 and deceleration > 0):
            raise ValueError("silence and deceleration must be > 0")
        self.drives, self.silence, self.deceleration = tuple(drives), silence, deceleration
        self.codec = codec or CanSimpleCodec()
        self._index = {d.node_id: i for i, d in enumerate(self.drives)}
        self._armed = np.zeros(len(self.drives), bool)
        self._requested_at = np.full(len(self.drives), float("-inf"))   # the host's last axis-state request
        self._encoder: list[bytes | None] = [None] * len(self.drives)   # the newest estimate, decoded when needed
        self._last_command: float | None = None     # none seen yet: nothing to guard
        self._last_feedback = float("-inf")           # the newest encoder frame's stamp
        self._feedback_since = float("-inf")          # when the drives' feedback last resumed after a gap
        self.state = WATCHING
        self.takeovers = 0
        self._ramp_start, self._ramp_rate = 0.0, np.zeros(len(self.drives))

    def ingest(self, can_id: int, data: bytes, arrival: float, *, is_extended: bool = False, is_remote: bool = False,
               is_error_frame: bool = False) -> None:
        """One frame seen on the wheel bus (never its own), taken at ``arrival`` (the guard's own clock: a stall of
        the guard's computer shows as a gap in the drives' feedback, whatever the frames' stamps say). Cheap: most
        frames are only noted, not decoded (the guard sees every period's commands and feedback)."""
        if is_extended or is_remote or is_error_frame:
            return
        node_id, message_id = split_arbitration_id(can_id)
        i = self._index.get(node_id)
        if i is None:
            return
        if message_id == MessageId.GET_ENCODER_ESTIMATES:
            self._encoder[i] = data
            if arrival - self._last_feedback > FEEDBACK_GAP:
                self._feedback_since = arrival
            self._last_feedback = arrival
        elif message_id == MessageId.HEARTBEAT:
            self._take_heartbeat(i, can_id, data, arrival)
        elif message_id in HOST_COMMANDS:
            self._take_command(i, message_id, can_id, data, arrival)

    def _take_command(self, i: int, message_id: int, can_id: int, data: bytes, arrival: float) -> None:
        """A host's command to wheel ``i``: it feeds the silence; its axis-state requests and Estop say whether
        the wheel is armed; Clear_Errors or a closed-loop request (activate) stands a guard that took over
        down, without idling what the host arms."""
        self._last_command = arrival
        if message_id == MessageId.ESTOP:
            self._armed[i], self._requested_at[i] = False, arrival
        elif message_id == MessageId.SET_AXIS_STATE:
            request = self.codec.decode(can_id, data)
            if isinstance(request, AxisStateRequest):
                self._armed[i] = request.state == AxisState.CLOSED_LOOP_CONTROL
                self._requested_at[i] = arrival
                if self._armed[i] and self.state != WATCHING:
                    self.state = WATCHING
        elif message_id == MessageId.CLEAR_ERRORS and self.state != WATCHING:
            self.state = WATCHING

    def _take_heartbeat(self, i: int, can_id: int, data: bytes, arrival: float) -> None:
        """A heartbeat says whether wheel ``i`` is armed, once the host's last axis-state request has settled
        (one already on its way says what the drive was before)."""
        heartbeat = self.codec.decode(can_id, data)
        if isinstance(heartbeat, Heartbeat) and arrival > self._requested_at[i] + HEARTBEAT_SETTLE:
            self._armed[i] = heartbeat.axis_state == AxisState.CLOSED_LOOP_CONTROL and not heartbeat.axis_error

    def _host_silent(self, now: float) -> bool:
        """Armed wheels, the drives heard, and no host command for ``silence`` (counted from the drives'
        feedback's return after a gap at the latest)."""
        if self._last_command is None or not self._armed.any() or now - self._last_feedback > FEEDBACK_GAP:
            return False
        return now - max(self._last_command, self._feedback_since) > self.silence

    def _rates(self) -> np.ndarray:
        """rad/s per wheel, from its newest encoder estimate (0 where none came)."""
        rates = np.zeros(len(self.drives))
        for i, (drive, data) in enumerate(zip(self.drives, self._encoder, strict=True)):
            estimate = None if data is None else self.codec.decode(drive.node_id << 5 | MessageId.GET_ENCODER_ESTIMATES,
                                                                   data)
            if isinstance(estimate, EncoderEstimate):
                rates[i] = drive.joint_velocity(estimate.velocity)
        return rates

    def tick(self, now: float) -> list[tuple[int, bytes]]:
        """The frames to send this period (none while a host commands the wheels). While stopping, every period
        sends the mode switch again with the setpoints: one lost frame cannot leave a wheel in torque mode."""
        if self.state == WATCHING:
            if not self._host_silent(now):
                return []
            self.state, self.takeovers = STOPPING, self.takeovers + 1
            self._ramp_start, self._ramp_rate = now, self._rates()
        if self.state == STOPPING:
            if now - self._ramp_start > float(np.abs(self._ramp_rate).max(initial=0.0)) / self.deceleration + SETTLE:
                self.state = STOPPED
                self._armed[:] = False
                return [self.codec.encode_axis_state(d.node_id, AxisState.IDLE) for d in self.drives]
            modes = [self.codec.encode_controller_mode(d.node_id, ControlMode.VELOCITY_CONTROL) for d in self.drives]
            return modes + self._setpoints(now)
        return []

    def _setpoints(self, now: float) -> list[tuple[int, bytes]]:
        """The ramp's velocity setpoints now: each wheel from its rate at the takeover to rest."""
        left = np.maximum(np.abs(self._ramp_rate) - self.deceleration * (now - self._ramp_start), 0.0)
        return [self.codec.encode_velocity(d.node_id, d.motor_turns(float(v)))
                for d, v in zip(self.drives, np.sign(self._ramp_rate) * left, strict=True)]
