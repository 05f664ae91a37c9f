"""Open the CAN buses: ``socketcan`` on the robot, python-can's in-process ``virtual`` bus in tests and sim,
``unix`` (``unix_can.UnixCanBus``) between the processes of a simulation on one machine.

Every node opens its buses and listens on them through this module, so the plumbing is the same everywhere:
``open_buses`` opens a node's buses (all or none: one that fails closes those already open) and turns a
bus that cannot be opened into a ``ConfigError`` naming it; ``send_frames`` sends a burst (as one packet
per receiver on ``unix``); ``drain`` takes what waits without waiting; ``listen`` receives from all of a
node's buses on one thread (a burst on two buses is one wake-up, not one per bus), with a receive timeout
short enough that stopping it at shutdown does not wait (python-can's notifier waits 1 s by default).
"""
from __future__ import annotations

import select
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import can
from can.interfaces.virtual import VirtualBus

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.hardware.unix_can import UnixCanBus
from mobmanip_ros.hardware.wire import WireMessage

REFUSED_INTERFACES = ("udp_multicast",)
"""Interfaces that would put CAN traffic on the host network."""
TIMESTAMP_PRESERVING_INTERFACES = ("virtual", "unix")
"""Interfaces on which a sender can give its frames their timestamps (``open_bus``'s ``preserve_timestamps``);
socketcan (vcan too) stamps every frame in the kernel."""
NOTIFIER_TIMEOUT = 0.05
"""s a notifier's receive waits before it looks whether it was stopped."""
SYSFS_NET = Path("/sys/class/net")
IFF_UP = 0x1
"""The administrative up flag of a network interface (linux/if.h), in /sys/class/net/<name>/flags."""


class WireVirtualBus(VirtualBus):
    """python-can's in-process ``virtual`` bus whose receivers also get each frame's send instant
    (``wire.WireMessage.sent``) beside the stamp it carries, as the ``unix`` bus gives it."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        super().send(WireMessage.of(msg, time.time()), timeout)


def check_interface_up(channel: str, sysfs: Path = SYSFS_NET) -> None:
    """``ConfigError`` if the socketcan interface ``channel`` exists but is down. Binding a CAN socket to a
    down interface succeeds; only its sends and receives then fail (ENETDOWN), so a node would start, log
    receive errors for ever and command nothing. (An absent interface is python-can's error to raise.)"""
    flags = sysfs / channel / "flags"
    try:
        up = int(flags.read_text(), 16) & IFF_UP
    except (OSError, ValueError):
        return
    if not up:
        raise ConfigError(f"CAN interface {channel} is down: bring it up first "
                          f"(sudo ip link set {channel} up type can bitrate 1000000)")


def open_bus(interface: str, channel: str, bitrate: float, receive_own_messages: bool = False,
             message_ids: tuple[int, ...] | None = None, preserve_timestamps: bool = False) -> can.BusABC:
    """A python-can bus; refuses multicast transports. For socketcan the bitrate is set by ``ip link``.

    ``message_ids``: receive only these CAN Simple message ids (any node), filtered by python-can
    (in the kernel on socketcan), so a consumer is not woken for frames it does not use.
    ``preserve_timestamps``: on ``virtual`` and ``unix``, frames reach receivers with the timestamp of the
    ``can.Message`` sent (an emulated device's wire time) instead of the send time; socketcan always stamps
    at reception, so it is refused there.
    """
    if interface in REFUSED_INTERFACES:
        raise ValueError(f"CAN interface {interface!r} multicasts on the host network; "
                         "use socketcan, virtual or unix")
    kwargs: dict = {"interface": interface, "channel": channel, "receive_own_messages": receive_own_messages}
    if preserve_timestamps:
        if interface not in TIMESTAMP_PRESERVING_INTERFACES:
            raise ValueError(f"CAN interface {interface!r} stamps frames itself: preserve_timestamps needs "
                             "virtual or unix")
        kwargs["preserve_timestamps"] = True
    if message_ids is not None:
        kwargs["can_filters"] = [{"can_id": i, "can_mask": 0x1F, "extended": False} for i in message_ids]
    if interface not in ("socketcan", "virtual", "unix"):
        kwargs["bitrate"] = int(bitrate)
    if interface == "socketcan":
        check_interface_up(channel)
    try:
        if interface in ("unix", "virtual"):   # unix: python-can finds it only where the package is installed
            del kwargs["interface"]
            return (UnixCanBus if interface == "unix" else WireVirtualBus)(**kwargs)
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ConfigError(f"cannot open CAN bus {channel!r} on interface {interface!r}: "
                          f"{type(exc).__name__}: {exc}") from exc


def open_buses(interface: str, channels: dict[str, str], bitrate: float,
               message_ids: tuple[int, ...] | None = None, preserve_timestamps: bool = False) -> dict[str, can.BusABC]:
    """``open_bus`` for each name -> channel; if one fails, the ones already open are shut down first."""
    buses: dict[str, can.BusABC] = {}
    try:
        for name, channel in channels.items():
            buses[name] = open_bus(interface, channel, bitrate, message_ids=message_ids,
                                   preserve_timestamps=preserve_timestamps)
    except Exception:
        for bus in buses.values():
            bus.shutdown()
        raise
    return buses


def send_frames(bus: can.BusABC, frames: Sequence[tuple[int, bytes]],
                timestamps: Sequence[float] | None = None) -> None:
    """Send standard-id frames (id, data) in order: on ``unix`` as one batch, elsewhere one by one (a CAN
    controller sends them one by one anyway). ``timestamps``: per frame, its wire time (s, wall clock), which
    receivers see where the bus preserves timestamps (default: now). Raises ``can.CanError`` as ``send`` does."""
    stamps = [time.time()] * len(frames) if timestamps is None else timestamps
    msgs = [can.Message(timestamp=stamp, arbitration_id=can_id, data=data, is_extended_id=False)
            for (can_id, data), stamp in zip(frames, stamps, strict=True)]
    if isinstance(bus, UnixCanBus):
        bus.send_batch(msgs)
        return
    for msg in msgs:
        bus.send(msg)


MAX_DRAIN = 64
"""Frames ``drain`` takes at most per call, so a flood on one bus cannot hold back the frames of the others."""


def drain(bus: can.BusABC, limit: int = MAX_DRAIN) -> list[can.Message]:
    """Up to ``limit`` frames waiting on ``bus`` that pass its filters, without waiting.

    Not ``recv(0)`` in a loop: python-can's ``recv`` gives up (None) at the first frame its filters drop when the
    timeout is 0, with the frames behind it still waiting. ``_recv_internal`` is the receive step every python-can
    interface implements; the filter check is the one ``recv`` applies. A receive that fails after frames were
    taken returns those frames (the next call meets the error); one that fails first raises.
    """
    frames: list[can.Message] = []
    while len(frames) < limit:
        try:
            msg, already_filtered = bus._recv_internal(timeout=0)  # noqa: SLF001 - see above
        except can.CanError:
            if frames:
                return frames
            raise
        if msg is None:
            return frames
        if already_filtered or bus._matches_filters(msg):  # noqa: SLF001
            frames.append(msg)
    return frames


MAX_BATCH = 1024
"""Frames one wake-up takes at most across its buses before ``on_batch``: a backlog after a stall is taken whole
(its consumer acts once, on the newest sample), and a flood still cannot hold the consumer off for ever."""


class BusListener:
    """Calls ``on_message(name, msg)`` for every frame received on the named buses, then ``on_batch()`` once per
    wake-up when all that waited has been taken, until ``stop()``.

    Buses with a file descriptor (socketcan, unix) share one thread, which drains every ready bus per wake-up;
    python-can's in-process ``virtual`` bus has none and gets a receive thread of its own. An exception out of
    a receive goes to ``on_error`` and the thread carries on.
    """

    def __init__(self, buses: Mapping[str, can.BusABC], on_message: Callable[[str, can.Message], None],
                 on_error: Callable[[Exception], None], on_batch: Callable[[], None] = lambda: None) -> None:
        self._on_message, self._on_error, self._on_batch = on_message, on_error, on_batch
        self._selectable: dict[int, tuple[str, can.BusABC]] = {}
        self._threads: list[threading.Thread] = []
        for name, bus in buses.items():
            try:
                self._selectable[bus.fileno()] = (name, bus)
            except NotImplementedError:
                self._threads.append(threading.Thread(target=self._receive, args=(name, bus), daemon=True,
                                                      name=f"can receive {name}"))
        if self._selectable:
            self._threads.append(threading.Thread(target=self._run, name="can receive", daemon=True))
        self._stopped = threading.Event()
        for thread in self._threads:
            thread.start()

    def _run(self) -> None:
        descriptors = list(self._selectable)
        while not self._stopped.is_set():
            try:
                ready, _, _ = select.select(descriptors, [], [], NOTIFIER_TIMEOUT)
                self._take_ready(ready)
            except Exception as exc:  # noqa: BLE001 - receiving must go on (or end with stop())
                if self._stopped.is_set():
                    return
                self._report(exc)
                self._stopped.wait(NOTIFIER_TIMEOUT)

    def _take_ready(self, ready: list[int]) -> None:
        """Drain the ready buses, then ``on_batch`` once if any frame came (also when a receive failed part-way:
        what was delivered is acted on)."""
        taken = 0
        try:
            while ready and taken < MAX_BATCH:
                still = []
                for fd in ready:
                    name, bus = self._selectable[fd]
                    frames = drain(bus)
                    taken += len(frames)
                    for msg in frames:
                        self._deliver(name, msg)
                    if len(frames) == MAX_DRAIN:
                        still.append(fd)
                ready = still
        finally:
            if taken:
                self._batch_done()

    def _receive(self, name: str, bus: can.BusABC) -> None:
        """One bus without a descriptor: wait for a frame, then take all that waits behind it."""
        while not self._stopped.is_set():
            try:
                first = bus.recv(NOTIFIER_TIMEOUT)
                if first is None:
                    continue
                self._deliver(name, first)
                taken = 1
                try:
                    while taken < MAX_BATCH and (frames := drain(bus)):
                        taken += len(frames)
                        for msg in frames:
                            self._deliver(name, msg)
                finally:
                    self._batch_done()
            except Exception as exc:  # noqa: BLE001
                if self._stopped.is_set():
                    return
                self._report(exc)
                self._stopped.wait(NOTIFIER_TIMEOUT)

    def _batch_done(self) -> None:
        try:
            self._on_batch()
        except Exception as exc:  # noqa: BLE001
            self._report(exc)

    def _deliver(self, name: str, msg: can.Message) -> None:
        """One frame to ``on_message``; what it raises is reported, and the frames after it still go."""
        try:
            self._on_message(name, msg)
        except Exception as exc:  # noqa: BLE001
            self._report(exc)

    def _report(self, exc: Exception) -> None:
        try:
            self._on_error(exc)
        except Exception:  # noqa: BLE001 - a failing error handler must not end receiving
            pass

    def stop(self) -> None:
        """Stop receiving (before the buses are shut down)."""
        self._stopped.set()
        for thread in self._threads:
            if thread.is_alive() and threading.current_thread() is not thread:
                thread.join(2 * NOTIFIER_TIMEOUT + 1.0)


def listen(buses: Mapping[str, can.BusABC], on_message: Callable[[str, can.Message], None],
           on_error: Callable[[Exception], None], on_batch: Callable[[], None] = lambda: None) -> BusListener:
    """Start receiving from ``buses`` (name -> bus): ``on_message(name, msg)`` per frame, ``on_batch()`` after each
    wake-up's frames."""
    return BusListener(buses, on_message, on_error, on_batch)
