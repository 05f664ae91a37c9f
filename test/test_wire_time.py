"""The send instant the simulation's buses record beside each frame's stamp (issue 24 item 2), against the
clock read around the send, on the unix bus between processes' sockets and on the in-process virtual bus."""
from __future__ import annotations

import copy
import os
import shutil
import tempfile
import time

import can
import pytest

from mobmanip_ros.hardware.bus import open_bus, send_frames
from mobmanip_ros.hardware.wire import WireMessage, wire_time

RECEIVE_TIMEOUT = 5.0
"""s: a frame sent on an idle bus arrives long before this."""


@pytest.fixture(params=["unix", "virtual"])
def bus_pair(request):
    """(sender preserving stamps, sender stamping at send, receiver) on one channel of ``interface``."""
    directory = tempfile.mkdtemp(prefix="wire-", dir="/tmp")
    channel = os.path.join(directory, "bus") if request.param == "unix" else f"wire-{os.getpid()}"
    opened = [open_bus(request.param, channel, 1e6, preserve_timestamps=True),
              open_bus(request.param, channel, 1e6), open_bus(request.param, channel, 1e6)]
    yield opened
    for bus in opened:
        bus.shutdown()
    shutil.rmtree(directory)


def test_a_preserved_stamp_arrives_with_the_instant_it_was_sent(bus_pair) -> None:
    preserving, _, receiver = bus_pair
    before = time.time()
    send_frames(preserving, [(0x009, b"\x01"), (0x014, b"\x02")], timestamps=[1.25, 1.5])
    after = time.time()
    received = [receiver.recv(RECEIVE_TIMEOUT) for _ in range(2)]
    assert [m.timestamp for m in received] == [1.25, 1.5]
    assert all(isinstance(m, WireMessage) and before <= m.sent <= after for m in received)
    assert [wire_time(m) for m in received] == [m.sent for m in received]


def test_without_preserved_stamps_the_stamp_is_the_send_instant(bus_pair) -> None:
    _, stamping, receiver = bus_pair
    before = time.time()
    stamping.send(can.Message(arbitration_id=0x009, data=b"\x03", is_extended_id=False, timestamp=7.0))
    after = time.time()
    msg = receiver.recv(RECEIVE_TIMEOUT)
    assert before <= msg.timestamp <= after
    assert wire_time(msg) == pytest.approx(msg.timestamp, abs=after - before)


def test_a_socketcan_frame_is_stamped_on_the_wire_and_a_copy_keeps_the_send_instant() -> None:
    plain = can.Message(timestamp=3.5, arbitration_id=0x009, is_extended_id=False)
    assert wire_time(plain) == 3.5
    wired = WireMessage(sent=4.0, timestamp=3.5, arbitration_id=0x009, data=b"\x05\x06", is_extended_id=False)
    assert isinstance(copy.copy(wired), WireMessage) and copy.copy(wired).sent == 4.0
    twin = copy.deepcopy(wired)
    assert isinstance(twin, WireMessage) and (twin.sent, twin.timestamp, bytes(twin.data)) == (4.0, 3.5, b"\x05\x06")
    assert twin.equals(wired, timestamp_delta=0.0)
    twin.data[0] = 0
    assert wired.data[0] == 5
