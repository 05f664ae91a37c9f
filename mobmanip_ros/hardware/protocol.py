"""ODrive CAN Simple frames (firmware 0.6), packed and unpacked by cantools from ``config/odrive_cansimple.dbc``.

Arbitration id = ``node_id << 5 | message_id`` (11-bit standard ids). Decoding
never raises on bad input: a frame that is not ours, has the wrong length or
carries a non-finite value comes back as a ``Rejected`` with its reason.

The DBC is the one description of the frames. The hot messages (encoder
estimates, Iq and torque commands, several hundred per control period) are
byte-aligned little-endian floats; for them the codec compiles the DBC's
layout into a ``struct`` format once at load, ten times faster than packing
signal by signal; the others go through cantools.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

import cantools

from mobmanip_ros.resources import config_file

NODE_ID_MAX = 0x3F


class MessageId(IntEnum):
    HEARTBEAT = 0x001
    ESTOP = 0x002
    GET_ERROR = 0x003
    SET_AXIS_STATE = 0x007
    GET_ENCODER_ESTIMATES = 0x009
    SET_CONTROLLER_MODE = 0x00B
    SET_INPUT_VEL = 0x00D
    SET_INPUT_TORQUE = 0x00E
    GET_IQ = 0x014
    CLEAR_ERRORS = 0x018


class AxisState(IntEnum):
    """ODrive axis states used here (``ODriveAxisState``)."""

    UNDEFINED = 0
    IDLE = 1
    CLOSED_LOOP_CONTROL = 8


class ControlMode(IntEnum):
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2


class InputMode(IntEnum):
    PASSTHROUGH = 1


class ProcedureResult(IntEnum):
    """ODrive 0.6 ``ODriveProcedureResult`` values used here (Heartbeat's Procedure_Result)."""

    SUCCESS = 0
    BUSY = 1        # in CLOSED_LOOP_CONTROL (firmware 0.6.11 and later)
    DISARMED = 3    # an error disarmed the axis, or a closed-loop request was refused for a latched error


# ODrive 0.6 ``ODriveError`` bits (Heartbeat's Axis_Error, Get_Error's Active_Errors and Disarm_Reason), values as in
# odriverobotics/ros_odrive odrive_base/include/odrive_enums.h; firmware 0.5's AxisError bits differ.
AXIS_ERROR_CURRENT_LIMIT_VIOLATION = 0x0000_1000
"""ODriveError.CURRENT_LIMIT_VIOLATION: the motor current exceeded the drive's hard current limit."""
AXIS_ERROR_WATCHDOG_TIMER_EXPIRED = 0x0100_0000
"""ODriveError.WATCHDOG_TIMER_EXPIRED: no command within the watchdog timeout."""
AXIS_ERROR_ESTOP_REQUESTED = 0x0200_0000
"""ODriveError.ESTOP_REQUESTED: an Estop message disarmed the axis."""


@dataclass(frozen=True)
class EncoderEstimate:
    node_id: int
    position: float   # turns (motor)
    velocity: float   # turns/s (motor)


@dataclass(frozen=True)
class IqFeedback:
    node_id: int
    setpoint: float   # A
    measured: float   # A


@dataclass(frozen=True)
class Heartbeat:
    node_id: int
    axis_error: int           # active ODriveError bits
    axis_state: int
    procedure_result: int = ProcedureResult.SUCCESS
    trajectory_done: bool = False


@dataclass(frozen=True)
class ErrorStatus:
    """Get_Error: the active errors and the error that disarmed the axis."""

    node_id: int
    active_errors: int
    disarm_reason: int


@dataclass(frozen=True)
class TorqueCommand:
    node_id: int
    torque: float     # N*m (motor)


@dataclass(frozen=True)
class VelocityCommand:
    node_id: int
    velocity: float   # turns/s (motor)
    torque_feedforward: float   # N*m (motor)


@dataclass(frozen=True)
class ClearErrorsRequest:
    node_id: int


@dataclass(frozen=True)
class EstopRequest:
    node_id: int


@dataclass(frozen=True)
class AxisStateRequest:
    node_id: int
    state: int


@dataclass(frozen=True)
class ControllerModeRequest:
    node_id: int
    control_mode: int
    input_mode: int


@dataclass(frozen=True)
class Rejected:
    """A frame the decoder would not accept, and why (one of ``REJECT_REASONS``)."""

    arbitration_id: int
    reason: str


REJECT_REASONS = ("extended_id", "remote_frame", "unknown_message", "wrong_length", "non_finite", "unknown_node")

Decoded = (EncoderEstimate | IqFeedback | Heartbeat | ErrorStatus | TorqueCommand | VelocityCommand | AxisStateRequest
           | ControllerModeRequest | ClearErrorsRequest | EstopRequest)
_FLOAT_MESSAGES = {MessageId.GET_ENCODER_ESTIMATES: EncoderEstimate, MessageId.GET_IQ: IqFeedback,
                   MessageId.SET_INPUT_TORQUE: TorqueCommand, MessageId.SET_INPUT_VEL: VelocityCommand}


def arbitration_id(node_id: int, message: MessageId) -> int:
    """The 11-bit id of ``message`` for axis ``node_id``."""
    if not 0 <= node_id <= NODE_ID_MAX:
        raise ValueError(f"CAN Simple node id must be 0..{NODE_ID_MAX}, got {node_id}")
    return (node_id << 5) | int(message)


def split_arbitration_id(can_id: int) -> tuple[int, int]:
    """(node_id, message id) of an 11-bit CAN Simple id."""
    return can_id >> 5, can_id & 0x1F


def compile_float_layout(message: cantools.database.Message) -> struct.Struct | None:
    """A struct for a message made only of byte-aligned little-endian 32-bit floats, else None."""
    signals = sorted(message.signals, key=lambda sg: sg.start)
    if not signals or any(sg.byte_order != "little_endian" or not sg.is_float or sg.length != 32 or sg.start % 8
                          or sg.scale != 1 or sg.offset != 0 for sg in signals):
        return None
    layout, position = "<", 0
    for sg in signals:
        layout += "x" * (sg.start // 8 - position) + "f"
        position = sg.start // 8 + 4
    return struct.Struct(layout + "x" * (message.length - position))


SHORT_COMMANDS = {MessageId.SET_AXIS_STATE: 4, MessageId.SET_INPUT_TORQUE: 4}
"""Host commands a drive also takes in this many bytes (up to their last signal), where the DBC says 8: ODrive's
own examples (ODriveResources examples/can_simple.py) and ros_odrive send them so. Every other frame must have
the DBC's length."""


class CanSimpleCodec:
    """Encode and decode the CAN Simple messages this package uses."""

    def __init__(self, dbc_path: str | Path | None = None) -> None:
        self._db = cantools.database.load_file(str(dbc_path or config_file("odrive_cansimple.dbc")))
        self._by_id = {m.frame_id: m for m in self._db.messages}
        missing = {int(m) for m in MessageId} - set(self._by_id)
        if missing:
            raise ValueError(f"DBC lacks CAN Simple messages {sorted(missing)}")
        self._fast = {i: layout for i, m in self._by_id.items() if (layout := compile_float_layout(m)) is not None}
        self._shortest = {i: SHORT_COMMANDS.get(i, m.length) for i, m in self._by_id.items()}
        self._float_decoders = {int(i): (self._fast[int(i)], self._shortest[int(i)], self._by_id[int(i)].length, kind)
                                for i, kind in _FLOAT_MESSAGES.items()}
        """Per all-float message id: (layout, shortest, DBC length, decoded type): ``decode``'s hot path, one
        lookup per frame (a drive's feedback is two such frames per period)."""

    def _encode(self, node_id: int, message: MessageId, signals: dict[str, float]) -> tuple[int, bytes]:
        return arbitration_id(node_id, message), self._by_id[int(message)].encode(signals, scaling=False)

    def _encode_floats(self, node_id: int, message: MessageId, *values: float) -> tuple[int, bytes]:
        """Hot-path encode of an all-float message (values in the DBC's signal order)."""
        return arbitration_id(node_id, message), self._fast[int(message)].pack(*values)

    def encode_torque(self, node_id: int, torque: float) -> tuple[int, bytes]:
        if not math.isfinite(torque):
            raise ValueError(f"torque command for node {node_id} is not finite: {torque}")
        return self._encode_floats(node_id, MessageId.SET_INPUT_TORQUE, torque)

    def encode_velocity(self, node_id: int, velocity: float, torque_feedforward: float = 0.0) -> tuple[int, bytes]:
        if not (math.isfinite(velocity) and math.isfinite(torque_feedforward)):
            raise ValueError(f"velocity command for node {node_id} is not finite: {velocity}, {torque_feedforward}")
        return self._encode_floats(node_id, MessageId.SET_INPUT_VEL, velocity, torque_feedforward)

    def encode_estop(self, node_id: int) -> tuple[int, bytes]:
        return self._encode(node_id, MessageId.ESTOP, {})

    def encode_clear_errors(self, node_id: int) -> tuple[int, bytes]:
        return self._encode(node_id, MessageId.CLEAR_ERRORS, {"Identify": 0})

    def encode_axis_state(self, node_id: int, state: AxisState) -> tuple[int, bytes]:
        return self._encode(node_id, MessageId.SET_AXIS_STATE, {"Axis_Requested_State": int(state)})

    def encode_controller_mode(self, node_id: int, control: ControlMode = ControlMode.TORQUE_CONTROL,
                               input_mode: InputMode = InputMode.PASSTHROUGH) -> tuple[int, bytes]:
        return self._encode(node_id, MessageId.SET_CONTROLLER_MODE,
                            {"Control_Mode": int(control), "Input_Mode": int(input_mode)})

    def encode_encoder_estimate(self, node_id: int, position: float, velocity: float) -> tuple[int, bytes]:
        return self._encode_floats(node_id, MessageId.GET_ENCODER_ESTIMATES, position, velocity)

    def encode_iq(self, node_id: int, setpoint: float, measured: float) -> tuple[int, bytes]:
        return self._encode_floats(node_id, MessageId.GET_IQ, setpoint, measured)

    def encode_heartbeat(self, node_id: int, axis_error: int, axis_state: int,
                         procedure_result: int = ProcedureResult.SUCCESS) -> tuple[int, bytes]:
        return self._encode(node_id, MessageId.HEARTBEAT, {
            "Axis_Error": axis_error, "Axis_State": axis_state, "Procedure_Result": int(procedure_result),
            "Trajectory_Done_Flag": 0})

    def encode_error_status(self, node_id: int, active_errors: int, disarm_reason: int) -> tuple[int, bytes]:
        return self._encode(node_id, MessageId.GET_ERROR,
                            {"Active_Errors": active_errors, "Disarm_Reason": disarm_reason})

    def decode(self, can_id: int, data: bytes, *, is_extended: bool = False,
               is_remote: bool = False) -> Decoded | Rejected:
        """Decode one frame; never raises."""
        if is_extended:
            return Rejected(can_id, "extended_id")
        if is_remote:
            return Rejected(can_id, "remote_frame")
        node_id, message_id = split_arbitration_id(can_id)
        floats = self._float_decoders.get(message_id)
        if floats is not None:
            layout, shortest, length, kind = floats
            if not shortest <= len(data) <= length:
                return Rejected(can_id, "wrong_length")
            values = layout.unpack(data if len(data) == length else bytes(data).ljust(length, b"\0"))
            # float32 values cannot overflow a float64 sum, so it is finite exactly when every value is.
            if not math.isfinite(sum(values)):
                return Rejected(can_id, "non_finite")
            return kind(node_id, *values)
        message = self._by_id.get(message_id)
        if message is None:
            return Rejected(can_id, "unknown_message")
        if not self._shortest[message_id] <= len(data) <= message.length:
            return Rejected(can_id, "wrong_length")
        s = message.decode(bytes(data).ljust(message.length, b"\0"), scaling=False, decode_choices=False)
        if any(isinstance(v, float) and not math.isfinite(v) for v in s.values()):
            return Rejected(can_id, "non_finite")
        match MessageId(message_id):
            case MessageId.HEARTBEAT:
                return Heartbeat(node_id, int(s["Axis_Error"]), int(s["Axis_State"]), int(s["Procedure_Result"]),
                                 bool(s["Trajectory_Done_Flag"]))
            case MessageId.GET_ERROR:
                return ErrorStatus(node_id, int(s["Active_Errors"]), int(s["Disarm_Reason"]))
            case MessageId.SET_AXIS_STATE:
                return AxisStateRequest(node_id, int(s["Axis_Requested_State"]))
            case MessageId.SET_CONTROLLER_MODE:
                return ControllerModeRequest(node_id, int(s["Control_Mode"]), int(s["Input_Mode"]))
            case MessageId.CLEAR_ERRORS:
                return ClearErrorsRequest(node_id)
            case MessageId.ESTOP:
                return EstopRequest(node_id)
            case _:
                return Rejected(can_id, "unknown_message")
