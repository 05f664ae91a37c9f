"""bench_realtime's latency rules on hand-made frames (issue 24 item 2): from the sample's stamp and from the
wire, each torque command against the newest encoder frame before it, each topic message against the wire
instant of its sample's last frame. Expected values worked out by hand from the frame times below."""
from __future__ import annotations

import numpy as np
import pytest
from sensor_msgs.msg import JointState

from mobmanip_ros.hardware.protocol import MessageId, arbitration_id
from mobmanip_ros.hardware.wire import WireMessage
from mobmanip_ros.ros import conversions
from mobmanip_ros.tools.bench_realtime import BusTimes

T0 = 1_700_000_000.0
"""s, wall clock: the example's epoch, where a float resolves 0.24 us (hence the 1 us tolerance)."""


def frame(node: int, message: MessageId, stamp: float, sent: float) -> WireMessage:
    return WireMessage(sent=T0 + sent, timestamp=T0 + stamp, arbitration_id=arbitration_id(node, message),
                       is_extended_id=False, data=bytes(8))


def example() -> BusTimes:
    """Two samples (stamped 0 and 4 ms; two drives each) that the fake sent 1.0-1.2 ms and 1.5-1.6 ms after
    their stamps, a torque after each, and frames the rule must ignore (Iq, a torque to another node)."""
    times = BusTimes()
    for msg in (frame(0, MessageId.GET_ENCODER_ESTIMATES, 0.000, 0.0010),
                frame(1, MessageId.GET_ENCODER_ESTIMATES, 0.000, 0.0012),
                frame(1, MessageId.GET_IQ, 0.000, 0.0013),
                frame(0, MessageId.SET_INPUT_TORQUE, 0.0020, 0.0020),    # 2.0 ms after stamp, 0.8 after the wire
                frame(1, MessageId.SET_INPUT_TORQUE, 0.0021, 0.0021),    # another node: not counted
                frame(0, MessageId.GET_ENCODER_ESTIMATES, 0.004, 0.0055),
                frame(1, MessageId.GET_ENCODER_ESTIMATES, 0.004, 0.0056),
                frame(0, MessageId.SET_INPUT_TORQUE, 0.0061, 0.0061)):   # 2.1 ms after stamp, 0.5 after the wire
        times.record(msg)
    return times


def test_torque_latency_from_the_stamp_and_from_the_wire() -> None:
    times = example()
    assert times.to_torque_ms(T0, wire=False) == pytest.approx([2.0, 2.1], abs=1e-3)
    assert times.to_torque_ms(T0, wire=True) == pytest.approx([0.8, 0.5], abs=1e-3)
    assert times.to_torque_ms(T0 + 0.003, wire=True) == pytest.approx([0.5], abs=1e-3)


def test_topic_latency_from_the_wire_instant_of_the_samples_last_frame() -> None:
    times = example()

    def message(stamp: float) -> JointState:
        msg = JointState()
        msg.header.stamp = conversions.stamp_from_seconds(T0 + stamp)
        return msg

    received = [(T0 + 0.0030, message(0.000)), (T0 + 0.0070, message(0.004)), (T0 + 0.0090, message(0.008))]
    latencies = times.to_topic_ms(received, T0)
    assert latencies == pytest.approx([1.8, 1.4], abs=1e-3)   # the 8 ms sample's frames never came: left out
    assert times.to_topic_ms(received, T0 + 0.005).size == 1
    assert isinstance(latencies, np.ndarray)
