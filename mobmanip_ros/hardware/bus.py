"""Open the CAN buses: ``socketcan`` on the robot, python-can's in-process ``virtual`` bus in tests and sim,
``unix`` (``unix_can.UnixCanBus``) between the processes of a simulation on one machine.

Every node opens its buses and listens on them through this module, so the plumbing is the same everywhere:
``open_buses`` opens a node's buses (all or none: one that fails closes those already open) and turns a
bus that cannot be opened into a ``ConfigError`` naming it; ``send_frames`` sends a burst (as one packet
per receiver on ``unix``); ``listen`` starts a notifier whose receive
timeout is short enough that stopping it at shutdown does not wait (python-can's default waits 1 s).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import can

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.hardware.unix_can import UnixCanBus

REFUSED_INTERFACES = ("udp_multicast",)
"""Interfaces that would put CAN traffic on the host network."""
NOTIFIER_TIMEOUT = 0.05
"""s a notifier's receive waits before it looks whether it was stopped."""


def open_bus(interface: str, channel: str, bitrate: float, receive_own_messages: bool = False,
             message_ids: tuple[int, ...] | None = None) -> can.BusABC:
    """A python-can bus; refuses multicast transports. For socketcan the bitrate is set by ``ip link``.

    ``message_ids``: receive only these CAN Simple message ids (any node), filtered by python-can
    (in the kernel on socketcan), so a consumer is not woken for frames it does not use.
    """
    if interface in REFUSED_INTERFACES:
        raise ValueError(f"CAN interface {interface!r} multicasts on the host network; "
                         "use socketcan, virtual or unix")
    kwargs: dict = {"interface": interface, "channel": channel, "receive_own_messages": receive_own_messages}
    if message_ids is not None:
        kwargs["can_filters"] = [{"can_id": i, "can_mask": 0x1F, "extended": False} for i in message_ids]
    if interface not in ("socketcan", "virtual", "unix"):
        kwargs["bitrate"] = int(bitrate)
    try:
        if interface == "unix":   # python-can finds it by its entry point only where the package is installed
            del kwargs["interface"]
            return UnixCanBus(**kwargs)
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ConfigError(f"cannot open CAN bus {channel!r} on interface {interface!r}: "
                          f"{type(exc).__name__}: {exc}") from exc


def open_buses(interface: str, channels: dict[str, str], bitrate: float,
               message_ids: tuple[int, ...] | None = None) -> dict[str, can.BusABC]:
    """``open_bus`` for each name -> channel; if one fails, the ones already open are shut down first."""
    buses: dict[str, can.BusABC] = {}
    try:
        for name, channel in channels.items():
            buses[name] = open_bus(interface, channel, bitrate, message_ids=message_ids)
    except Exception:
        for bus in buses.values():
            bus.shutdown()
        raise
    return buses


def send_frames(bus: can.BusABC, frames: Sequence[tuple[int, bytes]]) -> None:
    """Send standard-id frames (id, data) in order: on ``unix`` as one batch, elsewhere one by one (a CAN
    controller sends them one by one anyway). Raises ``can.CanError`` as ``send`` does."""
    msgs = [can.Message(arbitration_id=can_id, data=data, is_extended_id=False) for can_id, data in frames]
    if isinstance(bus, UnixCanBus):
        bus.send_batch(msgs)
        return
    for msg in msgs:
        bus.send(msg)


def listen(bus: can.BusABC, on_message: Callable[[can.Message], None]) -> can.Notifier:
    """A notifier thread calling ``on_message`` for every frame received on ``bus``."""
    return can.Notifier(bus, [on_message], timeout=NOTIFIER_TIMEOUT)
