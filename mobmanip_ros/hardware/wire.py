"""The instant a CAN frame went on the wire, beside the stamp it carries (issue 24 item 2).

An emulated drive stamps its feedback with the instant of the sample it reports (``preserve_timestamps``), which
lies before the fake hardware's plant step and send. So a latency measured from that stamp counts the fake's
own work. The buses of a simulation (``unix``, and ``virtual`` as ``bus.open_bus`` opens it) therefore also
record when the sender handed the frame to the bus: ``WireMessage.sent``. On socketcan the kernel stamps a
frame when it is received, which is that instant on a real bus: ``wire_time`` is its ``timestamp`` there.
"""
from __future__ import annotations

import can


class WireMessage(can.Message):
    """A received frame that also carries ``sent``: s (``time.time()``), when its sender put it on the bus."""

    __slots__ = ("sent",)

    def __init__(self, *, sent: float, **fields: object) -> None:
        super().__init__(**fields)
        self.sent = sent

    @classmethod
    def of(cls, msg: can.Message, sent: float) -> WireMessage:
        """``msg``'s every field (its data copied), sent at ``sent``."""
        return cls(sent=sent, timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                   is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                   is_error_frame=msg.is_error_frame, channel=msg.channel, dlc=msg.dlc, data=bytearray(msg.data),
                   is_fd=msg.is_fd, is_rx=msg.is_rx, bitrate_switch=msg.bitrate_switch,
                   error_state_indicator=msg.error_state_indicator)

    def __copy__(self) -> WireMessage:
        return self.of(self, self.sent)

    def __deepcopy__(self, memo: dict) -> WireMessage:
        """python-can's copies build a plain ``can.Message``; these keep the class and ``sent``."""
        return self.of(self, self.sent)


def wire_time(msg: can.Message) -> float:
    """s (wall clock): when ``msg`` went on the wire; a frame without ``sent`` (socketcan) is stamped at it."""
    return msg.sent if isinstance(msg, WireMessage) else msg.timestamp
