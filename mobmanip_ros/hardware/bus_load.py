"""CAN bus load of the configured traffic, and the 70 % rule.

A classical CAN data frame with an 11-bit id and n data bytes has
47 + 8n bits before stuffing, and at most floor((34 + 8n - 1) / 4) stuff bits
(the 34 + 8n bits from SOF to the CRC are stuffable), so an 8-byte frame is
111 bits at best and 135 bits at worst. Loads here use the worst case.
Per drive and control cycle: one torque command, one encoder estimate and one
Iq frame; plus its heartbeat at ``heartbeat_rate``.
"""
from __future__ import annotations

from dataclasses import dataclass

from mobmanip_ros.hardware.drives import DriveLayout

FRAMES_PER_CYCLE_PER_DRIVE = 3
LOAD_WARNING = 0.70


def frame_bits(data_bytes: int = 8, worst_case: bool = True) -> int:
    """Bits on the wire of one standard-id classical CAN data frame (with the 3-bit interframe space)."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"classical CAN carries 0..8 data bytes, got {data_bytes}")
    bits = 47 + 8 * data_bytes
    return bits + ((34 + 8 * data_bytes - 1) // 4 if worst_case else 0)


@dataclass(frozen=True)
class BusLoad:
    bus: str
    drives: int
    frames_per_second: float
    load: float   # fraction of the bitrate, worst-case stuffing

    @property
    def over_warning(self) -> bool:
        return self.load > LOAD_WARNING

    def describe(self) -> str:
        return (f"bus {self.bus}: {self.drives} drives, {self.frames_per_second:.0f} frames/s, "
                f"{100 * self.load:.1f} % of the bitrate")


def bus_loads(layout: DriveLayout, control_rate: float) -> list[BusLoad]:
    """Worst-case load of every bus at ``control_rate`` (Hz)."""
    out = []
    for bus in sorted({d.bus for d in layout.drives}):
        n = len(layout.on_bus(bus))
        fps = n * (FRAMES_PER_CYCLE_PER_DRIVE * control_rate + layout.heartbeat_rate)
        out.append(BusLoad(bus, n, fps, fps * frame_bits() / layout.bitrate))
    return out


def check_bus_load(layout: DriveLayout, control_rate: float) -> list[str]:
    """Warnings for buses over 70 %; raises ``ValueError`` for a bus over 100 % (it cannot carry the traffic)."""
    warnings = []
    for load in bus_loads(layout, control_rate):
        if load.load >= 1.0:
            raise ValueError(f"{load.describe()}: the bus cannot carry this traffic; lower the control rate "
                             "or move drives to another bus")
        if load.over_warning:
            warnings.append(f"{load.describe()}: over {100 * LOAD_WARNING:.0f} %, frames will queue and jitter")
    return warnings
