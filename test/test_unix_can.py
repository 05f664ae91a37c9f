"""UnixCanBus: python-can's bus between processes over Unix-domain sockets (interface ``unix``).

Peers in other processes are this file's ``PEER`` script run with ``python -c``; they print the frames
they get as JSON lines, so every field is compared with the frame the test built.
"""
from __future__ import annotations

import asyncio
import json
import logging
import os
import queue
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can
import pytest

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.hardware.bus import drain, listen, open_bus, send_frames
from mobmanip_ros.hardware.unix_can import MAX_VERDICTS, UnixCanBus, _Peer, channel_directory

ROOT = Path(__file__).resolve().parents[1]
LINE_TIMEOUT = 60.0
"""s a peer may take to answer (a bound against hangs, not a timing goal)."""
CHUNK = 200
"""frames a peer sends before it waits for the test: fewer than a receive buffer holds (about 270)."""

PEER = r'''
import json, select, sys
import can
from mobmanip_ros.hardware.unix_can import UnixCanBus

def fields(msg):
    return {"arbitration_id": msg.arbitration_id, "is_extended_id": msg.is_extended_id,
            "is_remote_frame": msg.is_remote_frame, "is_error_frame": msg.is_error_frame, "dlc": msg.dlc,
            "data": bytes(msg.data).hex(), "is_fd": msg.is_fd, "bitrate_switch": msg.bitrate_switch,
            "error_state_indicator": msg.error_state_indicator, "timestamp": msg.timestamp, "is_rx": msg.is_rx}

channel, mode, count, arbitration_id = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[5])
filters = json.loads(sys.argv[4])
bus = UnixCanBus(channel, can_filters=filters)
print("ready", flush=True)
if mode == "echo":      # print each frame and send it back
    for _ in range(count):
        msg = bus.recv(60)
        print(json.dumps(fields(msg)), flush=True)
        bus.send(msg)
elif mode == "send":    # frames numbered 0..count-1, a chunk at a time, each chunk after a line on stdin
    for first in range(0, count, 200):
        sys.stdin.readline()
        for n in range(first, min(first + 200, count)):
            bus.send(can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=n.to_bytes(4, "little")))
elif mode == "watch":   # per line on stdin: was the socket woken, then the frames
    for _ in sys.stdin:
        woken = bool(select.select([bus.fileno()], [], [], 0.3)[0])
        frames = []
        while (msg := bus.recv(0.1)) is not None:
            frames.append(fields(msg))
        print(json.dumps({"woken": woken, "frames": frames}), flush=True)
sys.stdin.read()        # "idle" and the others: stay until the test closes stdin
bus.shutdown()
'''


class Peer:
    """A ``UnixCanBus`` in another OS process, running ``PEER``."""

    def __init__(self, channel: str, mode: str = "idle", count: int = 0, filters: list | None = None,
                 arbitration_id: int = 0) -> None:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
        self.process = subprocess.Popen(
            [sys.executable, "-c", PEER, channel, mode, str(count), json.dumps(filters), str(arbitration_id)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
        self._lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()
        assert self.line() == "ready"

    def _read(self) -> None:
        for line in self.process.stdout:
            self._lines.put(line.strip())

    def line(self) -> str:
        try:
            return self._lines.get(timeout=LINE_TIMEOUT)
        except queue.Empty:
            raise AssertionError(f"peer said nothing for {LINE_TIMEOUT} s (exit code {self.process.poll()})") \
                from None

    def json(self) -> dict:
        return json.loads(self.line())

    def tell(self, text: str = "go") -> None:
        self.process.stdin.write(text + "\n")
        self.process.stdin.flush()

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(LINE_TIMEOUT)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.stdin.close()
            assert self.process.wait(LINE_TIMEOUT) == 0


@pytest.fixture
def channel():
    """An empty channel directory of its own, with a short path (socket paths are at most 107 bytes)."""
    directory = tempfile.mkdtemp(prefix="ucan-", dir="/tmp")
    yield os.path.join(directory, "bus")
    shutil.rmtree(directory)


@pytest.fixture
def buses():
    """Buses opened in the test; shut down at its end."""
    opened: list[can.BusABC] = []
    yield opened
    for bus in opened:
        bus.shutdown()


def opened(buses: list, *args, **kwargs) -> UnixCanBus:
    bus = UnixCanBus(*args, **kwargs)
    buses.append(bus)
    return bus


def frame(msg: dict) -> tuple:
    return tuple(msg[k] for k in ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "dlc",
                                  "data", "is_fd", "bitrate_switch", "error_state_indicator"))


def fields(msg: can.Message) -> tuple:
    return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.dlc,
            bytes(msg.data).hex(), msg.is_fd, msg.bitrate_switch, msg.error_state_indicator)


def every_kind_of_frame() -> list[can.Message]:
    return [can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(range(8))),
            can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, data=b"\xff\x00\x80"),
            can.Message(arbitration_id=0x123, is_extended_id=False, is_remote_frame=True, dlc=4),
            can.Message(arbitration_id=0x18DA00F1, is_extended_id=True, is_remote_frame=True, dlc=0),
            can.Message(arbitration_id=0x004, is_extended_id=False, is_error_frame=True, data=bytes(8)),
            can.Message(arbitration_id=0x001, is_extended_id=False, data=b""),
            can.Message(arbitration_id=0x55, is_extended_id=False, is_fd=True, bitrate_switch=True,
                        error_state_indicator=True, data=bytes(range(64)))]


def test_every_frame_field_round_trips_between_two_processes(channel: str, buses: list) -> None:
    sent = every_kind_of_frame()
    peer = Peer(channel, "echo", len(sent))
    bus = opened(buses, channel)
    for msg in sent:
        before = time.time()
        bus.send(msg)
        after = time.time()
        there = peer.json()
        assert frame(there) == fields(msg)
        assert before <= there["timestamp"] <= after, "stamped with time.time() at send"
        assert there["is_rx"]
        back = bus.recv(LINE_TIMEOUT)
        assert fields(back) == fields(msg)
        assert there["timestamp"] <= back.timestamp <= time.time(), "stamped again when the peer sent it back"
        assert back.is_rx and back.channel == channel
    peer.close()


def test_a_bus_that_preserves_timestamps_delivers_each_frames_own(channel: str, buses: list) -> None:
    # An emulated drive stamps each frame with its wire time (python-can's virtual bus has the same option): the
    # receiver in another process gets exactly those, not the send time; a plain bus sending back stamps anew.
    stamps = [1000.25, 1000.004, 2.0e9 + 0.125]
    peer = Peer(channel, "echo", len(stamps))
    bus = opened(buses, channel, preserve_timestamps=True)
    bus.send_batch([can.Message(timestamp=t, arbitration_id=0x29 + i, is_extended_id=False, data=bytes([i]))
                    for i, t in enumerate(stamps)])
    there = [peer.json() for _ in stamps]
    assert [m["timestamp"] for m in there] == stamps
    assert [m["arbitration_id"] for m in there] == [0x29, 0x2A, 0x2B]
    before = time.time()
    back = [bus.recv(LINE_TIMEOUT) for _ in stamps]
    assert all(before - 1.0 <= m.timestamp <= time.time() for m in back), "the peer's bus stamps at send"
    peer.close()


def test_preserved_timestamps_through_open_bus_and_send_frames_refused_on_socketcan() -> None:
    name = f"test_unix_can_wire_{os.getpid()}"
    for interface in ("unix", "virtual"):
        drive = open_bus(interface, name, 1e6, preserve_timestamps=True)
        host = open_bus(interface, name, 1e6)
        try:
            send_frames(drive, [(0x029, bytes(8)), (0x049, bytes(8))], [5.5, 5.75])
            got = [host.recv(LINE_TIMEOUT) for _ in range(2)]
            assert [(m.arbitration_id, m.timestamp) for m in got] == [(0x029, 5.5), (0x049, 5.75)], interface
            send_frames(host, [(0x00C, bytes(8))], [5.5])     # a bus that does not preserve them stamps at send
            assert drive.recv(LINE_TIMEOUT).timestamp > 1e9
            before = time.time()
            send_frames(drive, [(0x029, bytes(8))])           # no wire time given: now, never 0
            assert before <= host.recv(LINE_TIMEOUT).timestamp <= time.time()
        finally:
            drive.shutdown()
            host.shutdown()
    with pytest.raises(ValueError, match="preserve_timestamps"):
        open_bus("socketcan", "can0", 1e6, preserve_timestamps=True)


def test_frames_of_each_sender_arrive_in_order(channel: str, buses: list) -> None:
    count = 10_000
    bus = opened(buses, channel)
    senders = {0x100: Peer(channel, "send", count, arbitration_id=0x100),
               0x200: Peer(channel, "send", count, arbitration_id=0x200)}
    got: dict[int, list[int]] = {i: [] for i in senders}
    for peer in senders.values():
        peer.tell()
    while any(len(numbers) < count for numbers in got.values()):
        msg = bus.recv(LINE_TIMEOUT)
        assert msg is not None, f"frames stopped after {[len(n) for n in got.values()]}"
        numbers = got[msg.arbitration_id]
        numbers.append(int.from_bytes(msg.data, "little"))
        if len(numbers) % CHUNK == 0 and len(numbers) < count:
            senders[msg.arbitration_id].tell()
    for numbers in got.values():
        assert numbers == list(range(count))
    assert bus.rx_overflows == 0
    for peer in senders.values():
        peer.close()


def connected_encoder_watcher(channel: str, buses: list) -> tuple[Peer, UnixCanBus]:
    """(a "watch" peer taking encoder estimates only, a bus here that has sent it one frame and seen it arrive):
    the first frame also has the peer accept the sender's connection."""
    receiver = Peer(channel, "watch", filters=[{"can_id": 0x009, "can_mask": 0x1F, "extended": False}])
    bus = opened(buses, channel)
    bus.send(can.Message(arbitration_id=0x009, is_extended_id=False, data=b"\x00"))
    receiver.tell()
    first = receiver.json()
    assert first["woken"] and [(f["arbitration_id"], f["data"]) for f in first["frames"]] == [(0x009, "00")]
    return receiver, bus


def test_a_filtered_out_frame_never_reaches_the_receiver_process(channel: str, buses: list) -> None:
    receiver, bus = connected_encoder_watcher(channel, buses)
    for node in range(8):
        for message_id in (0x001, 0x00E, 0x014):
            bus.send(can.Message(arbitration_id=node << 5 | message_id, is_extended_id=False, data=b"\x01"))
    bus.send(can.Message(arbitration_id=0x029, is_extended_id=True, data=b"\x02"))   # right id, extended
    receiver.tell()
    assert receiver.json() == {"woken": False, "frames": []}
    bus.send(can.Message(arbitration_id=0x0E0, is_extended_id=False, data=b"\x03"))
    bus.send(can.Message(arbitration_id=0x069, is_extended_id=False, data=b"\x04"))
    receiver.tell()
    answer = receiver.json()
    assert answer["woken"]
    assert [(f["arbitration_id"], f["data"]) for f in answer["frames"]] == [(0x069, "04")]
    receiver.close()


def test_a_batch_arrives_in_order_with_every_field_filtered_per_frame(channel: str, buses: list) -> None:
    receiver, bus = connected_encoder_watcher(channel, buses)
    batch = [can.Message(arbitration_id=node << 5 | message_id, is_extended_id=False, data=bytes([node, message_id]))
             for node in range(6) for message_id in (0x009, 0x014, 0x001)]
    before = time.time()
    bus.send_batch(batch)
    receiver.tell()
    answer = receiver.json()
    assert answer["woken"]
    taken = [m for m in batch if m.arbitration_id & 0x1F == 0x009]
    assert [frame(f) for f in answer["frames"]] == [fields(m) for m in taken]
    assert all(before <= f["timestamp"] <= time.time() for f in answer["frames"])
    receiver.close()


def test_the_rest_of_a_batch_keeps_the_bus_readable_until_taken(channel: str, buses: list) -> None:
    sender, receiver = opened(buses, channel), opened(buses, channel)
    count = 3 * 64 + 5      # more than one packet's worth
    sender.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))   # single frames and batches: one sequence
    sender.send_batch([can.Message(arbitration_id=0x100, is_extended_id=False, data=n.to_bytes(2, "little"))
                       for n in range(count)])
    got = []
    while len(got) < count + 1:
        assert select.select([receiver.fileno()], [], [], LINE_TIMEOUT)[0], f"not readable after {len(got)} frames"
        got.append(receiver.recv(0))
    assert got[0].arbitration_id == 0x7FF
    assert [int.from_bytes(m.data, "little") for m in got[1:]] == list(range(count))
    assert not select.select([receiver.fileno()], [], [], 0.3)[0], "readable with nothing left"
    assert receiver.recv(0) is None
    assert receiver.rx_overflows == 0


def test_filters_set_later_reach_the_senders(channel: str, buses: list) -> None:
    sender, receiver = opened(buses, channel), opened(buses, channel)
    sender.send(can.Message(arbitration_id=0x021, is_extended_id=False))
    assert receiver.recv(LINE_TIMEOUT).arbitration_id == 0x021   # (the first frame also accepts the sender)
    receiver.set_filters([{"can_id": 0x009, "can_mask": 0x1F}])
    sender.send(can.Message(arbitration_id=0x021, is_extended_id=False))
    assert not select.select([receiver.fileno()], [], [], 0.3)[0]
    receiver.set_filters(None)
    sender.send(can.Message(arbitration_id=0x021, is_extended_id=False, data=b"\x05"))
    assert bytes(receiver.recv(LINE_TIMEOUT).data) == b"\x05"



def test_a_peers_cached_verdicts_follow_python_cans_rule_and_stay_bounded() -> None:
    """The per-peer verdict cache against python-can's own ``_matches_filters`` on a virtual bus with the same
    filters, over more distinct ids than the cache holds, asked twice, and again after the filters change."""
    stages = ([{"can_id": 0x009, "can_mask": 0x1F, "extended": False}, {"can_id": 0x1ABCDE00, "can_mask": 0x1FFFFF00}],
              [{"can_id": 0x021, "can_mask": 0x7FF}])
    ids = [*range(0, 0x800, 1), *range(0x1ABCDE00 - 2 * MAX_VERDICTS, 0x1ABCDE00 + 0x200, 3)]
    local, remote = socket.socketpair()
    reference = can.Bus(interface="virtual", channel="verdicts")
    try:
        peer = _Peer(local, is_self=False)
        for stage in stages:
            reference.set_filters(stage)
            peer.set_filters(tuple((f["can_id"], f["can_mask"], f.get("extended")) for f in stage), b"x")
            for _ in range(2):
                for can_id in ids:
                    for extended in (False, True) if can_id <= 0x7FF else (True,):
                        expected = reference._matches_filters(can.Message(arbitration_id=can_id,
                                                                          is_extended_id=extended))
                        assert peer.takes(can_id, extended) is expected, (stage, hex(can_id), extended)
                        assert len(peer._verdicts) <= MAX_VERDICTS
    finally:
        reference.shutdown()
        local.close()
        remote.close()


INVALID_FILTERS = {
    "not_json": (b'[{"can_id": 9', "not JSON"),
    "not_utf8": (b"\xff\xfe\xff", "not JSON"),
    "an_object_not_a_list": (b'{"can_id": 9, "can_mask": 31}', "not a list"),
    "null": (b"null", "not a list"),
    "entry_not_an_object": (b'[{"can_id": 9, "can_mask": 31}, 9]', "entry 1 is not an object"),
    "no_can_id": (b'[{"can_mask": 31}]', "entry 0 has no can_id"),
    "no_can_mask": (b'[{"can_id": 9}]', "entry 0 has no can_mask"),
    "string_id": (b'[{"can_id": "x", "can_mask": 2047}]', "entry 0: can_id 'x' is not an integer"),
    "float_mask": (b'[{"can_id": 9, "can_mask": 31.0}]', "entry 0: can_mask 31.0 is not an integer"),
    "bool_id": (b'[{"can_id": true, "can_mask": 31}]', "entry 0: can_id True is not an integer"),
    "negative_id": (b'[{"can_id": -1, "can_mask": 31}]', "entry 0: can_id -1 is outside 0..0x1fffffff"),
    "id_over_11_bits": (b'[{"can_id": 2048, "can_mask": 31, "extended": false}]',
                        "entry 0: can_id 2048 is outside 0..0x7ff"),
    "mask_over_29_bits": (b'[{"can_id": 9, "can_mask": 536870912, "extended": true}]',
                          "entry 0: can_mask 536870912 is outside 0..0x1fffffff"),
    "extended_not_a_bool": (b'[{"can_id": 9, "can_mask": 31, "extended": 1}]',
                            "entry 0: extended 1 is not true, false or null"),
    "one_bad_entry_among_good": (b'[{"can_id": 9, "can_mask": 31, "extended": false}, '
                                 b'{"can_id": "x", "can_mask": 2047}]', "entry 1: can_id 'x' is not an integer"),
}


def publish(bus: UnixCanBus, content: bytes) -> None:
    """Overwrite ``bus``'s filters file as a peer would publish it (atomically: the directory changes)."""
    temporary = bus._filters_path.with_name(bus._filters_path.name + ".tmp")
    temporary.write_bytes(content)
    os.replace(temporary, bus._filters_path)


@pytest.mark.parametrize("content, reason", INVALID_FILTERS.values(), ids=INVALID_FILTERS.keys())
def test_a_peers_invalid_filters_are_logged_once_and_it_gets_every_frame(channel: str, buses: list, caplog,
                                                                         content: bytes, reason: str) -> None:
    # A peer's filters file another program wrote: the senders must not fail on it, and (since a dropped entry could
    # have taken frames the others do not) the peer gets every frame; its own bus has no filters here, so the frames
    # it returns are those sent to it.
    sender, receiver = opened(buses, channel), opened(buses, channel)
    publish(receiver, content)
    sent = [can.Message(arbitration_id=0x021, is_extended_id=False, data=b"\x01"),     # the good entry's filter
            can.Message(arbitration_id=0x009, is_extended_id=False, data=b"\x02"),     # would drop all but 0x009
            can.Message(arbitration_id=0x12345, is_extended_id=True, data=b"\x03"),
            can.Message(arbitration_id=0x7FF, is_extended_id=False, data=b"\x04")]
    with caplog.at_level(logging.WARNING, logger="mobmanip_ros.hardware.unix_can"):
        sender.send(sent[0])
        publish(receiver, content)                     # the same content again: read again, not logged again
        sender.send_batch(sent[1:])
        got = [receiver.recv(LINE_TIMEOUT) for _ in sent]
        assert [fields(m) for m in got if m is not None] == [fields(m) for m in sent]
        assert receiver.recv(0.2) is None
    warnings = [r for r in caplog.records if r.name == "mobmanip_ros.hardware.unix_can"]
    assert len(warnings) == 1, [r.getMessage() for r in warnings]
    assert warnings[0].levelno == logging.WARNING
    assert receiver._id in warnings[0].getMessage() and reason in warnings[0].getMessage()
    receiver.set_filters([{"can_id": 0x009, "can_mask": 0x1F, "extended": False}])   # valid again: filtered again
    sender.send(can.Message(arbitration_id=0x021, is_extended_id=False))
    assert not select.select([receiver.fileno()], [], [], 0.3)[0]
    sender.send(can.Message(arbitration_id=0x029, is_extended_id=False))
    assert receiver.recv(LINE_TIMEOUT).arbitration_id == 0x029


def test_own_messages_only_when_asked(channel: str, buses: list) -> None:
    echoing, plain, other = (opened(buses, channel, receive_own_messages=True), opened(buses, channel),
                             opened(buses, channel))
    echoing.send(can.Message(arbitration_id=0x10, data=b"e"))
    plain.send(can.Message(arbitration_id=0x11, data=b"p"))
    own = echoing.recv(LINE_TIMEOUT)
    assert (own.arbitration_id, own.is_rx) == (0x10, False)
    assert echoing.recv(LINE_TIMEOUT).arbitration_id == 0x11
    assert plain.recv(LINE_TIMEOUT).arbitration_id == 0x10
    assert plain.recv(0.2) is None, "a bus without receive_own_messages does not get its own frame"
    assert [other.recv(LINE_TIMEOUT).arbitration_id for _ in range(2)] == [0x10, 0x11]


def test_a_send_with_no_other_node_raises(channel: str, buses: list) -> None:
    alone = opened(buses, channel, receive_own_messages=True)
    with pytest.raises(can.CanOperationError, match="no other node"):
        alone.send(can.Message(arbitration_id=0x10))
    assert alone.recv(0.1) is None, "a frame nobody acknowledged is not echoed either"


@pytest.mark.parametrize("peer_filters", [None, [{"can_id": 0x7FF, "can_mask": 0x7FF}]],
                         ids=["takes_the_frames", "filters_them_out"])
def test_a_killed_last_peer_makes_the_next_send_raise(channel: str, buses: list, peer_filters: list | None) -> None:
    peer = Peer(channel, filters=peer_filters)
    bus = opened(buses, channel)
    msg = can.Message(arbitration_id=0x21, is_extended_id=False, data=b"x")
    bus.send(msg)
    peer.kill()
    with pytest.raises(can.CanOperationError, match="no other node"):
        bus.send(msg)
    assert sorted(os.listdir(channel)) == sorted(f"{bus._id}{s}" for s in (".filters", ".sock")), \
        "the dead peer's files are removed"


def test_a_killed_peer_is_dropped_while_others_still_receive(channel: str, buses: list) -> None:
    doomed, survivor = Peer(channel), Peer(channel, "watch")
    bus = opened(buses, channel)
    doomed.kill()
    for n in range(3):
        bus.send(can.Message(arbitration_id=0x21, is_extended_id=False, data=bytes([n])))
    survivor.tell()
    assert [f["data"] for f in survivor.json()["frames"]] == ["00", "01", "02"]
    assert not any(name.startswith(f"{doomed.process.pid}-") for name in os.listdir(channel))
    survivor.close()


def test_stale_files_of_a_killed_process_do_not_break_a_new_instance(channel: str, buses: list) -> None:
    Peer(channel, filters=[{"can_id": 1, "can_mask": 0x1F}]).kill()
    stale = os.listdir(channel)
    assert len(stale) == 2, f"a killed process leaves its socket and filters: {stale}"
    Path(channel, "4242-0badc0de.filters.tmp").write_text("[")   # killed while publishing its filters
    first = opened(buses, channel)
    assert sorted(os.listdir(channel)) == sorted(f"{first._id}{s}" for s in (".filters", ".sock"))
    with pytest.raises(can.CanOperationError, match="no other node"):
        first.send(can.Message(arbitration_id=0x21))
    second = opened(buses, channel)
    first.send(can.Message(arbitration_id=0x21, data=b"ok"))
    assert bytes(second.recv(LINE_TIMEOUT).data) == b"ok"


def test_a_scan_while_a_node_is_still_starting_does_not_take_it_for_dead(channel: str, buses: list,
                                                                         monkeypatch) -> None:
    """Another node's scan in the moment between a new node's bind and its listen (seen as a node failing to
    start when ten processes opened one channel at once): the newcomer must stay reachable."""
    first = opened(buses, channel)
    bind = UnixCanBus._bind

    def bind_then_let_the_other_scan(self) -> None:
        bind(self)
        first._directory_mtime = -1          # as if the directory changed since its last scan
        with first._send_lock:
            first._refresh_peers()             # noqa: SLF001 - the scan another node's send would do now
    monkeypatch.setattr(UnixCanBus, "_bind", bind_then_let_the_other_scan)
    second = opened(buses, channel)
    monkeypatch.undo()
    first.send(can.Message(arbitration_id=0x21, data=b"seen"))
    assert bytes(second.recv(LINE_TIMEOUT).data) == b"seen"
    assert sorted(os.listdir(channel)) == sorted(f"{b._id}{s}" for b in (first, second) for s in (".filters", ".sock"))


def test_a_staging_socket_left_by_a_killed_node_is_removed_a_young_one_kept(channel: str, buses: list) -> None:
    first = opened(buses, channel)
    old, young = Path(channel, ".4242-0badc0de.binding"), Path(channel, ".4243-0badc0de.binding")
    old.write_text("")
    young.write_text("")
    os.utime(old, (time.time() - 60, time.time() - 60))
    opened(buses, channel)                     # a newcomer: the others rescan the directory at their next send
    first.send(can.Message(arbitration_id=0x21))
    assert not old.exists() and young.exists()


def test_shutdown_removes_own_files_and_peers_see_it_leave(channel: str, buses: list) -> None:
    staying, leaving = opened(buses, channel), UnixCanBus(channel)
    staying.send(can.Message(arbitration_id=0x21))
    leaving.shutdown()
    assert sorted(os.listdir(channel)) == sorted(f"{staying._id}{s}" for s in (".filters", ".sock"))
    with pytest.raises(can.CanOperationError, match="no other node"):
        staying.send(can.Message(arbitration_id=0x21))


def test_channels_do_not_cross_talk(channel: str, buses: list) -> None:
    other_channel = channel + "_other"
    a1, a2 = opened(buses, channel), opened(buses, channel)
    b1, b2 = opened(buses, other_channel), opened(buses, other_channel)
    a1.send(can.Message(arbitration_id=0xA))
    b1.send(can.Message(arbitration_id=0xB))
    assert a2.recv(LINE_TIMEOUT).arbitration_id == 0xA
    assert b2.recv(LINE_TIMEOUT).arbitration_id == 0xB
    assert a2.recv(0.2) is None and b2.recv(0.2) is None
    assert channel_directory("sim_wheels") != channel_directory("sim_arm")
    assert channel_directory("sim_wheels").parent == channel_directory("sim_arm").parent


def test_a_full_receive_buffer_loses_frames_counted_and_never_blocks_the_sender(channel: str, buses: list) -> None:
    sender, stalled = opened(buses, channel), opened(buses, channel)

    def send_all() -> None:
        for n in range(2000):
            sender.send(can.Message(arbitration_id=0x1, data=n.to_bytes(4, "little")))

    sending = threading.Thread(target=send_all)
    sending.start()
    sending.join(LINE_TIMEOUT)
    assert not sending.is_alive(), "the sender blocked on a receiver that does not read"
    held = []
    while (msg := stalled.recv(0)) is not None:
        held.append(int.from_bytes(msg.data, "little"))
    assert 0 < len(held) < 2000
    assert held == list(range(len(held))), "the buffer keeps the oldest frames, like a CAN controller's FIFO"
    sender.send(can.Message(arbitration_id=0x1, data=(2000).to_bytes(4, "little")))
    assert int.from_bytes(stalled.recv(LINE_TIMEOUT).data, "little") == 2000
    assert stalled.rx_overflows == 2000 - len(held)


def test_recv_timeouts(channel: str, buses: list) -> None:
    sender, receiver = opened(buses, channel), opened(buses, channel)
    assert receiver.recv(0) is None
    start = time.monotonic()
    assert receiver.recv(0.2) is None
    assert time.monotonic() - start >= 0.2
    threading.Timer(0.1, lambda: sender.send(can.Message(arbitration_id=0x5))).start()
    assert receiver.recv(None).arbitration_id == 0x5


def test_works_under_notifiers(channel: str, buses: list) -> None:
    sender, threaded, buffered, awaited = (opened(buses, channel) for _ in range(4))
    got: list[int] = []
    listener = listen({"bus": threaded}, lambda _name, msg: got.append(msg.arbitration_id), pytest.fail)
    reader = can.BufferedReader()
    plain = can.Notifier(buffered, [reader])

    async def through_the_event_loop() -> list[int]:
        async_reader = can.AsyncBufferedReader()
        loop_notifier = can.Notifier(awaited, [async_reader], loop=asyncio.get_running_loop())
        for i in range(25):
            sender.send(can.Message(arbitration_id=i))
        sender.send_batch([can.Message(arbitration_id=i) for i in range(25, 50)])  # the loop reads by fileno()
        ids = [(await asyncio.wait_for(async_reader.get_message(), LINE_TIMEOUT)).arbitration_id for _ in range(50)]
        loop_notifier.stop()
        return ids

    assert asyncio.run(through_the_event_loop()) == list(range(50))
    assert [reader.get_message(LINE_TIMEOUT).arbitration_id for _ in range(50)] == list(range(50))
    deadline = time.monotonic() + LINE_TIMEOUT
    while len(got) < 50 and time.monotonic() < deadline:
        time.sleep(0.01)
    listener.stop()
    plain.stop()
    assert got == list(range(50))


def test_one_listener_takes_every_bus_by_name_the_virtual_one_too(channel: str, buses: list) -> None:
    other_channel = channel + "2"
    os.makedirs(other_channel)
    senders = {"arm": opened(buses, channel), "wheels": opened(buses, other_channel)}
    virtual_name = f"test_listener_{os.getpid()}"
    virtual_sender = can.Bus(interface="virtual", channel=virtual_name)
    receivers = {"arm": opened(buses, channel), "wheels": opened(buses, other_channel),
                 "virtual": can.Bus(interface="virtual", channel=virtual_name)}
    got: queue.Queue = queue.Queue()
    listener = listen(receivers, lambda name, msg: got.put((name, msg.arbitration_id)), pytest.fail)
    try:
        senders["arm"].send_batch([can.Message(arbitration_id=i) for i in range(3)])
        senders["wheels"].send(can.Message(arbitration_id=0x10))
        virtual_sender.send(can.Message(arbitration_id=0x20))
        received = [got.get(timeout=LINE_TIMEOUT) for _ in range(5)]
        assert sorted(received) == [("arm", 0), ("arm", 1), ("arm", 2), ("virtual", 0x20), ("wheels", 0x10)]
        assert [i for name, i in received if name == "arm"] == [0, 1, 2]
    finally:
        listener.stop()
        virtual_sender.shutdown()
        receivers["virtual"].shutdown()
    senders["arm"].send(can.Message(arbitration_id=0x30))
    time.sleep(0.2)
    assert got.empty(), "a stopped listener still delivered"


def test_a_receive_error_is_reported_and_receiving_goes_on(channel: str, buses: list) -> None:
    sender, receiver = opened(buses, channel), opened(buses, channel)
    real_receive, failures = receiver._recv_internal, [1]

    def fails_once(timeout):
        if failures[0]:
            failures[0] = 0
            raise can.CanOperationError("injected")
        return real_receive(timeout)

    receiver._recv_internal = fails_once
    errors: list[Exception] = []
    got: queue.Queue = queue.Queue()
    listener = listen({"bus": receiver}, lambda _name, msg: got.put(msg.arbitration_id), errors.append)
    try:
        sender.send(can.Message(arbitration_id=0x1))
        sender.send(can.Message(arbitration_id=0x2))
        assert [got.get(timeout=LINE_TIMEOUT), got.get(timeout=LINE_TIMEOUT)] == [0x1, 0x2]
        assert [str(e) for e in errors] == ["injected"]
    finally:
        listener.stop()


def test_open_bus_opens_unix_and_still_refuses_multicast(buses: list) -> None:
    name = f"test_unix_can_{os.getpid()}"
    try:
        controller = open_bus("unix", name, 1e6, message_ids=(0x009,))
        buses.append(controller)
        assert isinstance(controller, UnixCanBus)
        drive = open_bus("unix", name, 1e6)
        buses.append(drive)
        drive.send(can.Message(arbitration_id=0x029, is_extended_id=False))   # an encoder estimate
        assert controller.recv(LINE_TIMEOUT).arbitration_id == 0x029
        drive.send(can.Message(arbitration_id=0x02E, is_extended_id=False))   # a torque command: filtered out
        assert not select.select([controller.fileno()], [], [], 0.2)[0]
        assert controller.directory == channel_directory(name)
    finally:
        for bus in buses:
            bus.shutdown()
    assert not channel_directory(name).exists(), "the last node of a named channel removes its directory"
    with pytest.raises(ValueError, match="multicast"):
        open_bus("udp_multicast", "239.0.0.1", 1e6)
    with pytest.raises(ConfigError, match="unix"):
        open_bus("unix", "../elsewhere", 1e6)



def test_drain_takes_every_wanted_frame_behind_filtered_ones(buses: list) -> None:
    """python-can's recv(0) returns None at the first frame its filters drop (the in-process virtual bus filters
    in Python); drain goes on to the frames behind it."""
    name = f"test_drain_{os.getpid()}"
    sender = can.Bus(interface="virtual", channel=name)
    receiver = open_bus("virtual", name, 1e6, message_ids=(0x00E,))
    buses += [sender, receiver]
    wanted = [0x00E | node << 5 for node in range(4)]
    for can_id in wanted:
        sender.send(can.Message(arbitration_id=can_id - 0x00E + 0x009, is_extended_id=False))   # filtered out
        sender.send(can.Message(arbitration_id=can_id, is_extended_id=False))
    assert receiver.recv(0) is None, "python-can's behaviour this works around (it took the first dropped frame)"
    assert [m.arbitration_id for m in drain(receiver)] == wanted
    assert drain(receiver) == []
