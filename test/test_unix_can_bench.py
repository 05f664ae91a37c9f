"""bench_transport: the traffic it generates is the stack's, and it counts lost frames right."""
from __future__ import annotations

from array import array
from collections import Counter

import pytest

from mobmanip_ros.hardware.bus_load import bus_loads
from mobmanip_ros.hardware.protocol import MessageId
from mobmanip_ros.tools.bench_transport import Client, ClientResult, lost_frames, run_transport, stack_shape

pytestmark = pytest.mark.live


@pytest.mark.parametrize("rate", [100.0, 250.0])
def test_the_generated_traffic_is_the_bus_load_arithmetic(robot_layout, rate: float) -> None:
    clients = stack_shape(rate)
    for load in bus_loads(robot_layout, rate):
        drive, controller = (next(c for c in clients if (c.bus, c.role) == (load.bus, role))
                             for role in ("drive", "controller"))
        sent_per_second = (sum(rate / every for _, every in drive.sends)
                           + rate * len(controller.sends))   # the controller answers every period
        assert sent_per_second == pytest.approx(load.frames_per_second, rel=1e-6)
    assert {c.role for c in clients if c.message_ids is None} == {"recorder"}
    assert all(not c.takes(3 << 5 | MessageId.SET_INPUT_TORQUE) for c in clients if c.role == "controller")


def test_lost_frames_are_what_the_filter_takes_less_what_arrived() -> None:
    torque, estimate = 0x00E, 0x009
    clients = [Client("arm", "drive", (torque,), ((estimate, 1),)), Client("arm", "controller", (estimate,),
                                                                           ((torque, 1),)),
               Client("arm", "recorder", None, ()), Client("wheels", "recorder", None, ())]
    results = [ClientResult("drive", Counter({estimate: 100}), Counter({torque: 40}), array("d"), 0, 0),
               ClientResult("controller", Counter({torque: 50}), Counter({estimate: 100}), array("d"), 0, 0),
               ClientResult("recorder", Counter(), Counter({estimate: 97, torque: 50}), array("d"), 0, 0),
               ClientResult("wheels recorder", Counter(), Counter(), array("d"), 0, 0)]
    assert list(lost_frames(clients, results).values()) == [10, 0, 3, 0]


def test_a_short_run_on_the_unix_bus_loses_nothing() -> None:
    rate, duration = 50.0, 1.0
    clients = stack_shape(rate)
    result = run_transport("unix", clients, rate, duration, warmup=0.2)
    assert sum(result.lost.values()) == 0
    assert all(c.send_errors == 0 and c.rx_overflows == 0 for c in result.clients)
    drives = [r for c, r in zip(clients, result.clients, strict=True) if c.role == "drive"]
    heartbeats = 10   # per drive in 1 s
    assert [sum(r.sent.values()) for r in drives] == [4 * (2 * 50 + heartbeats), 6 * (2 * 50 + heartbeats)]
    assert result.latencies().size > 0 and (result.latencies() > 0).all()
    assert set(result.cpu) == {c.name for c in clients}
