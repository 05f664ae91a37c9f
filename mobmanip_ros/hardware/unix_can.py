"""A CAN bus between processes on one machine: python-can's ``BusABC`` over Unix-domain sockets (interface ``unix``).

python-can's ``virtual`` bus joins nodes of one process only, and vcan needs a kernel module. Here every bus
instance on a channel is a listening ``SOCK_SEQPACKET`` socket ``<id>.sock`` in the channel's directory:
a channel name such as ``sim_wheels`` is ``<tmp>/mobmanip-can-<uid>/sim_wheels/`` (made by its first
node, removed by its last), an absolute path is that directory itself. A sender connects once to every
other instance it finds there and sends each frame to those whose filters take it: each instance
publishes its ``can_filters`` in ``<id>.filters`` next to its socket, and senders re-read them when the
directory changes, so a process is never woken for a frame it filtered out (a new sender wakes it
once, to accept the connection). A filters file that is not python-can's ``can_filters`` (a JSON list of
``{"can_id", "can_mask"[, "extended"]}``: an id of 11 bits if ``extended`` is false, else of 29, a mask of 29,
``extended`` true, false or null) is logged once per content, and its instance is sent every frame as if it
had no filters: it filters itself on receive, as every python-can bus does. A single bad entry does the same,
it is not just dropped: filters are alternatives, so dropping one could withhold frames it was meant to take,
where sending every frame costs only wake-ups.

``send_batch`` hands a burst of frames (a drive set's feedback of one period, a controller's commands) to
each receiver as one packet: one system call per receiver and one wake-up of it, where frame by frame
there would be one of each per frame (the fake hardware's per-period burst is 12 frames on the arm bus).
The receiver still returns them one at a time, in order, each with its own fields.

Like CAN: frames of one sender arrive in order, stamped with ``time.time()`` at send (as python-can's
virtual bus does), or with the timestamp the sent ``can.Message`` carries if the sender's bus was opened with
``preserve_timestamps`` (python-can's virtual bus has the same option): an emulated drive stamps its frame with
the instant it would have been on the wire, as socketcan stamps a real one at reception, so a late sender
cannot make its samples look closer in time than they are. Either way every received frame is a
``wire.WireMessage`` whose ``sent`` is the send time, so a receiver can tell the sample's instant from the
wire's (issue 24). A send never blocks; a receiver whose buffer is
full loses frames (the kernel's socket buffer, about 270 frames per sender, like socketcan's), counted in
``rx_overflows``; a send that finds no other live instance on the channel raises ``can.CanOperationError`` (no node to
acknowledge). A peer whose process died is noticed by the kernel (hang-up or refused connection), dropped
and its stale files removed.

Datagram sockets would be simpler, but the kernel queues at most ``net.unix.max_dgram_qlen`` datagrams per
receiver (10 by default): one period's burst of frames already overflows it.
"""
from __future__ import annotations

import collections
import contextlib
import json
import logging
import os
import re
import secrets
import select
import socket
import struct
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
from can.typechecking import CanFilters

from mobmanip_ros.hardware.wire import WireMessage

LOG = logging.getLogger(__name__)
SOCKET_SUFFIX = ".sock"
FILTERS_SUFFIX = ".filters"
INSTANCE_ID = re.compile(r"\d+-[0-9a-f]{8}")
"""``<pid>-<random>``: the name of an instance's files."""
CHANNEL_NAME = re.compile(r"[A-Za-z0-9_.-]+")
MAX_SOCKET_PATH = 107
STAGING_LIFETIME = 10.0
"""s after which a staging socket left in a channel directory is taken for a killed instance's."""
"""bytes of an AF_UNIX path (108 with its terminating NUL)."""
FRAME = struct.Struct("<QddIBBB")
"""Per frame: per connection sequence number, stamp (the send time, or the sender's own), send time, arbitration
id, flags, dlc, data length; then the data."""
MAX_BATCH = 64
"""Frames in one packet at most (a longer batch goes as several packets)."""
MAX_DATA = 64
"""Data bytes of a CAN FD frame at most."""
MAX_PACKET = MAX_BATCH * (FRAME.size + MAX_DATA)
EXTENDED, REMOTE, ERROR, FD, BITRATE_SWITCH, ERROR_STATE, OWN = (1 << i for i in range(7))
RACY_MTIME_NS = 50_000_000
"""ns: a directory scanned this soon after its last change is scanned again (file times are coarse)."""
MAX_VERDICTS = 4096
"""Filter verdicts a sender keeps per peer (a peer meeting more distinct ids starts its cache again)."""
CompiledFilters = tuple[tuple[int, int, bool | None], ...]
"""(can_id, can_mask, extended or None) per filter; empty: every frame."""


def channel_directory(channel: str) -> Path:
    """The directory of ``channel``: itself if absolute, else a folder of the per-user default directory."""
    if os.path.isabs(channel):
        return Path(channel)
    if not CHANNEL_NAME.fullmatch(channel) or channel in (".", ".."):
        raise ValueError(f"unix CAN channel {channel!r}: use letters, digits, '_', '.', '-' or an absolute path")
    return Path(tempfile.gettempdir()) / f"mobmanip-can-{os.getuid()}" / channel


def _flags(msg: can.Message) -> int:
    return ((EXTENDED if msg.is_extended_id else 0) | (REMOTE if msg.is_remote_frame else 0)
            | (ERROR if msg.is_error_frame else 0) | (FD if msg.is_fd else 0)
            | (BITRATE_SWITCH if msg.bitrate_switch else 0) | (ERROR_STATE if msg.error_state_indicator else 0))


def _compiled(published: bytes) -> CompiledFilters:
    """A filters file's content, checked as python-can's ``can_filters``; ``ValueError`` says what is wrong."""
    try:
        filters = json.loads(published)
    except ValueError as exc:            # UnicodeDecodeError too
        raise ValueError(f"not JSON: {exc}") from None
    if not isinstance(filters, list):
        raise ValueError(f"not a list but {type(filters).__name__}")
    return tuple(_compiled_entry(index, entry) for index, entry in enumerate(filters))


def _compiled_entry(index: int, entry: object) -> tuple[int, int, bool | None]:
    if not isinstance(entry, dict):
        raise ValueError(f"entry {index} is not an object: {entry!r}")
    extended = entry.get("extended")
    if extended is not None and not isinstance(extended, bool):
        raise ValueError(f"entry {index}: extended {extended!r} is not true, false or null")
    for key, limit in (("can_id", 0x7FF if extended is False else 0x1FFFFFFF), ("can_mask", 0x1FFFFFFF)):
        if key not in entry:
            raise ValueError(f"entry {index} has no {key}")
        value = entry[key]
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"entry {index}: {key} {value!r} is not an integer")
        if not 0 <= value <= limit:
            raise ValueError(f"entry {index}: {key} {value} is outside 0..{limit:#x}")
    return entry["can_id"], entry["can_mask"], extended


def _takes(filters: CompiledFilters, arbitration_id: int, is_extended: bool) -> bool:
    """python-can's filter rule (``BusABC._matches_filters``): no filters take every frame."""
    if not filters:
        return True
    return any((extended is None or extended == is_extended) and (can_id ^ arbitration_id) & can_mask == 0
               for can_id, can_mask, extended in filters)


@dataclass
class _Peer:
    """Another instance (or this one, for own messages) as a sender sees it."""

    sock: socket.socket
    is_self: bool
    filters: CompiledFilters = ()
    published: bytes | None = None
    """Its filters file as last read: an invalid one is logged when its content is new."""
    next_sequence: int = 0
    _verdicts: dict[tuple[int, bool], bool] = field(default_factory=dict)
    """``takes`` per (arbitration id, extended) under the current filters: a sender meets the same few ids every
    period, and the filter walk per frame per peer was the fake hardware's largest cost of a send."""

    def set_filters(self, filters: CompiledFilters, published: bytes | None) -> None:
        """Filters taken from its file (``published``, None while there is none)."""
        self.filters, self.published = filters, published
        self._verdicts.clear()

    def takes(self, arbitration_id: int, is_extended: bool) -> bool:
        """Whether its filters take the frame (python-can's rule, ``_takes``)."""
        key = (arbitration_id, is_extended)
        verdict = self._verdicts.get(key)
        if verdict is None:
            if len(self._verdicts) >= MAX_VERDICTS:
                self._verdicts.clear()
            verdict = self._verdicts[key] = _takes(self.filters, arbitration_id, is_extended)
        return verdict


@dataclass
class _Inbound:
    """One sender's connection as the receiver sees it."""

    sock: socket.socket
    next_sequence: int = 0


class UnixCanBus(can.BusABC):
    """A python-can bus shared by the processes that open the same channel on this machine."""

    def __init__(self, channel: str, can_filters: CanFilters | None = None, receive_own_messages: bool = False,
                 preserve_timestamps: bool = False, **kwargs: object) -> None:
        self.channel = channel
        self.preserve_timestamps = preserve_timestamps
        self.directory = channel_directory(channel)
        self._id = f"{os.getpid()}-{secrets.token_hex(4)}"
        self._socket_path = self.directory / (self._id + SOCKET_SUFFIX)
        self._staging_path = self.directory / f".{self._id}.binding"   # no instance's name: scans ignore it
        self._filters_path = self.directory / (self._id + FILTERS_SUFFIX)
        if max(len(os.fsencode(p)) for p in (self._socket_path, self._staging_path)) > MAX_SOCKET_PATH:
            raise ValueError(f"unix CAN channel directory {self.directory} is too long for a socket path")
        self.rx_overflows = 0
        """Frames lost because this instance's receive buffer was full (seen at the sender's next frame)."""
        self._receive_own = receive_own_messages
        self._peers: dict[str, _Peer] = {}
        self._peer_by_fd: dict[int, str] = {}
        self._hangups = select.poll()
        self._send_lock = threading.Lock()
        self._directory_mtime = -1
        self._scanned_at = 0
        self._inbound: dict[int, _Inbound] = {}
        self._unread: collections.deque[can.Message] = collections.deque()
        self._unread_signal = os.eventfd(0, os.EFD_NONBLOCK)
        self._listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._poller = select.epoll()
        try:
            self._poller.register(self._unread_signal, select.EPOLLIN)
            self._listener.setblocking(False)
            self._bind()
            self._listener.listen(socket.SOMAXCONN)
            # Only a listening socket gets its instance name: a scan that found a bound, not yet listening one
            # would have its connection refused and take this instance for dead (and remove its files).
            os.rename(self._staging_path, self._socket_path)
            self._poller.register(self._listener, select.EPOLLIN)
            super().__init__(channel, can_filters=can_filters, **kwargs)   # publishes the filters
            self.channel_info = f"unix CAN channel {channel!r} at {self.directory}"
            with self._send_lock:
                self._refresh_peers()
        except BaseException:
            self._close()
            raise

    def _bind(self) -> None:
        """Bind the listener in the channel directory, made if missing (the last node of a channel removes it)."""
        while True:
            try:
                self.directory.mkdir(mode=0o700, parents=True, exist_ok=True)
                if self.directory.stat().st_uid != os.getuid():
                    raise PermissionError(f"unix CAN channel directory {self.directory} belongs to another user")
                return self._listener.bind(os.fspath(self._staging_path))
            except FileNotFoundError:
                continue   # the last node left and removed the directory after our mkdir

    def fileno(self) -> int:
        """A descriptor that is readable when a frame (or a new sender) is waiting."""
        return self._poller.fileno()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Hand ``msg`` to every other instance whose filters take it; never waits (``timeout`` is not needed)."""
        self.send_batch((msg,))

    def send_batch(self, msgs: Sequence[can.Message]) -> None:
        """``send`` each of ``msgs`` in order, as one packet per receiving instance (per ``MAX_BATCH`` frames)."""
        frames = [(msg.arbitration_id, msg.is_extended_id, _flags(msg), msg.dlc, bytes(msg.data), msg.timestamp)
                  for msg in msgs]
        if any(len(data) > MAX_DATA or not 0 <= dlc <= MAX_DATA for _, _, _, dlc, data, _ in frames):
            raise can.CanOperationError(f"{self.channel_info}: CAN (FD) frames carry at most {MAX_DATA} data bytes")
        with self._send_lock:
            if self._is_shutdown:
                raise can.CanOperationError(f"{self.channel_info} is shut down")
            self._refresh_peers()
            if all(peer.is_self for peer in self._peers.values()):
                raise can.CanOperationError(f"no other node on {self.channel_info} to acknowledge the frame")
            now = time.time()
            for peer_id, peer in list(self._peers.items()):
                taken = [f for f in frames if peer.takes(f[0], f[1])]
                own = OWN if peer.is_self else 0
                for start in range(0, len(taken), MAX_BATCH):
                    packet = bytearray()
                    for arbitration_id, _, flags, dlc, data, stamp in taken[start:start + MAX_BATCH]:
                        packet += FRAME.pack(peer.next_sequence, stamp if self.preserve_timestamps else now, now,
                                             arbitration_id, flags | own, dlc, len(data))
                        packet += data
                        peer.next_sequence += 1
                    try:
                        peer.sock.send(packet, socket.MSG_NOSIGNAL)
                    except BlockingIOError:
                        pass   # its receive buffer is full: the frames are lost, and it counts the gap
                    except OSError:
                        self._drop_peer(peer_id)
                        break

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame of a packet already read, else of the first ready sender (one packet at a time, so
        ``fileno()`` stays readable while any wait; ``_unread`` keeps it readable while a packet's rest waits)."""
        if self._unread:
            msg = self._unread.popleft()
            if not self._unread:
                os.eventfd_read(self._unread_signal)
            return msg, False
        listener = self._listener.fileno()
        while True:
            try:
                events = self._poller.poll(-1 if timeout is None else timeout)
            except (OSError, ValueError) as exc:   # ValueError: closed by shutdown() while we waited
                raise can.CanOperationError(f"{self.channel_info}: cannot receive: {exc}") from exc
            if all(fd != listener for fd, _ in events):
                break
            self._accept()
            timeout = 0     # a new sender's first frames may be waiting already
        for fd, _ in events:
            if fd != self._unread_signal and (msgs := self._read(self._inbound[fd])):
                if len(msgs) > 1:
                    self._unread.extend(msgs[1:])
                    os.eventfd_write(self._unread_signal, 1)
                return msgs[0], False
        return None, False

    def _accept(self) -> None:
        while True:
            try:
                sock, _ = self._listener.accept()
            except BlockingIOError:
                return
            sock.setblocking(False)
            self._inbound[sock.fileno()] = _Inbound(sock)
            self._poller.register(sock, select.EPOLLIN)

    def _read(self, inbound: _Inbound) -> list[WireMessage]:
        """The frames of the sender's next packet; none at its end of file (the connection is closed then)."""
        try:
            packet = inbound.sock.recv(MAX_PACKET)
        except BlockingIOError:
            return []
        except OSError:
            packet = b""
        if not packet:
            self._poller.unregister(inbound.sock)
            del self._inbound[inbound.sock.fileno()]
            inbound.sock.close()
            return []
        msgs, offset = [], 0
        while offset < len(packet):
            sequence, stamp, sent, arbitration_id, flags, dlc, length = FRAME.unpack_from(packet, offset)
            offset += FRAME.size + length
            self.rx_overflows += sequence - inbound.next_sequence
            inbound.next_sequence = sequence + 1
            msgs.append(WireMessage(
                sent=sent, timestamp=stamp, arbitration_id=arbitration_id, is_extended_id=bool(flags & EXTENDED),
                is_remote_frame=bool(flags & REMOTE), is_error_frame=bool(flags & ERROR), is_fd=bool(flags & FD),
                bitrate_switch=bool(flags & BITRATE_SWITCH), error_state_indicator=bool(flags & ERROR_STATE),
                dlc=dlc, data=packet[offset - length:offset], channel=self.channel, is_rx=not flags & OWN))
        return msgs

    def _apply_filters(self, filters: CanFilters | None) -> None:
        """Publish the filters for the senders (atomically: they never read half a file)."""
        temporary = self._filters_path.with_name(self._filters_path.name + ".tmp")
        temporary.write_text(json.dumps([dict(f) for f in filters or ()]))
        os.replace(temporary, self._filters_path)

    def _refresh_peers(self) -> None:
        """Drop peers that hung up; rescan the directory if it changed (caller holds the send lock)."""
        for fd, _ in self._hangups.poll(0):
            self._drop_peer(self._peer_by_fd[fd])
        try:
            mtime = os.stat(self.directory).st_mtime_ns
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: {exc}") from exc
        if mtime != self._directory_mtime or self._scanned_at - mtime < RACY_MTIME_NS:
            self._directory_mtime, self._scanned_at = mtime, time.time_ns()
            self._scan()

    def _scan(self) -> None:
        names = os.listdir(self.directory)
        present = {name.removesuffix(SOCKET_SUFFIX) for name in names
                   if name.endswith(SOCKET_SUFFIX) and INSTANCE_ID.fullmatch(name.removesuffix(SOCKET_SUFFIX))}
        for peer_id in set(self._peers) - present:
            self._drop_peer(peer_id)
        for peer_id in present:
            if peer_id == self._id and not self._receive_own:
                continue
            peer = self._peers.get(peer_id) or self._connect(peer_id)
            if peer is not None:
                self._read_filters(peer_id, peer)
        for name in names:   # files left by an instance whose socket is gone (killed while writing them)
            owner = name.lstrip(".").split(".", 1)[0]
            if (not name.endswith(SOCKET_SUFFIX) and INSTANCE_ID.fullmatch(owner) and owner not in present
                    and not (self.directory / (owner + SOCKET_SUFFIX)).exists()
                    and not (name.startswith(".") and self._young(name))):
                (self.directory / name).unlink(missing_ok=True)

    def _young(self, name: str) -> bool:
        """A staging socket (".<id>.binding") of an instance that may still be starting: it lives for
        microseconds between bind and rename, so one older than STAGING_LIFETIME was left by a killed one."""
        try:
            return time.time() - os.stat(self.directory / name).st_mtime < STAGING_LIFETIME
        except FileNotFoundError:
            return True

    def _connect(self, peer_id: str) -> _Peer | None:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        sock.setblocking(False)
        try:
            sock.connect(os.fspath(self.directory / (peer_id + SOCKET_SUFFIX)))
        except ConnectionRefusedError:   # nobody listens: its process died
            sock.close()
            self._remove_files(peer_id)
            return None
        except FileNotFoundError:        # it shut down since the scan
            sock.close()
            return None
        except OSError as exc:
            sock.close()
            raise can.CanOperationError(f"{self.channel_info}: cannot reach node {peer_id}: {exc}") from exc
        peer = self._peers[peer_id] = _Peer(sock, is_self=peer_id == self._id)
        self._peer_by_fd[sock.fileno()] = peer_id
        self._hangups.register(sock, select.POLLHUP)
        return peer

    def _read_filters(self, peer_id: str, peer: _Peer) -> None:
        """Take the peer's published filters; none (every frame) while its file is missing or invalid."""
        try:
            published = (self.directory / (peer_id + FILTERS_SUFFIX)).read_bytes()
        except OSError:                  # not written yet, or gone: send it everything, it filters itself
            peer.set_filters((), None)
            return
        if published == peer.published:
            return
        try:
            peer.set_filters(_compiled(published), published)
        except ValueError as exc:
            peer.set_filters((), published)
            LOG.warning("%s: node %s published invalid CAN filters (%s): sending it every frame",
                        self.channel_info, peer_id, exc)

    def _drop_peer(self, peer_id: str) -> None:
        """Forget a peer that hung up or vanished; if its process died, remove its files."""
        peer = self._peers.pop(peer_id)
        del self._peer_by_fd[peer.sock.fileno()]
        self._hangups.unregister(peer.sock)
        peer.sock.close()
        probe = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        probe.setblocking(False)
        try:
            probe.connect(os.fspath(self.directory / (peer_id + SOCKET_SUFFIX)))
        except ConnectionRefusedError:
            self._remove_files(peer_id)
        except OSError:
            pass   # its files are gone (it shut down), or it still listens
        finally:
            probe.close()

    def _remove_files(self, instance_id: str) -> None:
        for suffix in (FILTERS_SUFFIX, SOCKET_SUFFIX):
            (self.directory / (instance_id + suffix)).unlink(missing_ok=True)

    def shutdown(self) -> None:
        """Leave the channel: the other instances see the hang-up; this instance's files are removed."""
        if self._is_shutdown:
            return
        super().shutdown()
        self._close()

    def _close(self) -> None:
        with self._send_lock:
            for peer in self._peers.values():
                peer.sock.close()
            self._peers.clear()
        self._remove_files(self._id)
        self._staging_path.unlink(missing_ok=True)
        if not os.path.isabs(self.channel):
            with contextlib.suppress(OSError):   # other nodes are still on the channel
                self.directory.rmdir()
        for inbound in self._inbound.values():
            inbound.sock.close()
        self._listener.close()
        self._poller.close()
        os.close(self._unread_signal)
