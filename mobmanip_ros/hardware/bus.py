"""Open the CAN buses: ``socketcan`` on the robot, python-can's in-process ``virtual`` bus in tests and sim."""
from __future__ import annotations

import can

REFUSED_INTERFACES = ("udp_multicast",)
"""Interfaces that would put CAN traffic on the host network."""


def open_bus(interface: str, channel: str, bitrate: float, receive_own_messages: bool = False,
             message_ids: tuple[int, ...] | None = None) -> can.BusABC:
    """A python-can bus; refuses multicast transports. For socketcan the bitrate is set by ``ip link``.

    ``message_ids``: receive only these CAN Simple message ids (any node), filtered by python-can
    (in the kernel on socketcan), so a consumer is not woken for frames it does not use.
    Error frames still arrive (python-can enables them on socketcan; they are bus health): their
    arbitration id is an error class, so consumers pass ``msg.is_error_frame`` to ``FeedbackTracker.ingest``.
    """
    if interface in REFUSED_INTERFACES:
        raise ValueError(f"CAN interface {interface!r} multicasts on the host network; use socketcan or virtual")
    kwargs: dict = {"interface": interface, "channel": channel, "receive_own_messages": receive_own_messages}
    if message_ids is not None:
        kwargs["can_filters"] = [{"can_id": i, "can_mask": 0x1F, "extended": False} for i in message_ids]
    if interface not in ("socketcan", "virtual"):
        kwargs["bitrate"] = int(bitrate)
    return can.Bus(**kwargs)
