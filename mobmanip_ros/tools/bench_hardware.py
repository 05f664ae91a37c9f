"""``ros2 run mobmanip_ros mobmanip_bench_hardware``: CAN bus load and frame-to-topic latency of the hardware path.

Prints (1) the worst-case load of each bus at several control rates, and (2)
the latency from the CAN frame that completes a sample (the last encoder
estimate of a bus) to the /odom and /joint_states message it produces, median
and p99, with wheel_odometry and arm_joint_state in one process fed by a
synthetic drive sender on python-can's virtual bus at the control rate.
"""
from __future__ import annotations

import argparse
import threading
import time

import can
import numpy as np
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.bus_load import bus_loads
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.protocol import CanSimpleCodec
from mobmanip_ros.nodes.arm_joint_state import ArmJointState
from mobmanip_ros.nodes.wheel_odometry import WheelOdometry
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.conversions import seconds_from_stamp
from mobmanip_ros.ros.graph import RosGraph


def print_bus_loads(rates: list[float]) -> None:
    robot = load_robot_config(config_file("robot.yaml"))
    layout = load_drive_layout(config_file("drives.yaml"), robot.actuator_names)
    print("CAN bus load (worst-case bit stuffing, 135 bit per 8-byte frame, 1 Mbit/s):")
    print(f"{'rate Hz':>8} {'bus':>7} {'drives':>6} {'frames/s':>9} {'load %':>7}  verdict")
    for rate in rates:
        for load in bus_loads(layout, rate):
            verdict = "REFUSED (>100 %)" if load.load >= 1 else "warn (>70 %)" if load.over_warning else "ok"
            print(f"{rate:8.0f} {load.bus:>7} {load.drives:6d} {load.frames_per_second:9.0f} "
                  f"{100 * load.load:7.1f}  {verdict}")


def send_feedback(channels: dict[str, str], layout, rate: float, duration: float, stop: threading.Event) -> None:
    codec = CanSimpleCodec()
    buses = {b: can.Bus(interface="virtual", channel=channels[f"{'wheel' if b == 'wheels' else 'arm'}_bus_channel"])
             for b in ("wheels", "arm")}
    t_end, period, k = time.monotonic() + duration, 1.0 / rate, 0
    next_tick = time.monotonic()
    while time.monotonic() < t_end and not stop.is_set():
        for bus, drives in (("wheels", layout.on_bus("wheels")), ("arm", layout.on_bus("arm"))):
            for d in drives:
                for can_id, data in (codec.encode_iq(d.node_id, 0.1, 0.1),
                                     codec.encode_encoder_estimate(d.node_id, 1e-3 * k, 0.25)):
                    buses[bus].send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        k += 1
        next_tick += period
        time.sleep(max(0.0, next_tick - time.monotonic()))
    for b in buses.values():
        b.shutdown()


def latencies(probe, topic: str, after: float) -> np.ndarray:
    """Arrival minus stamp (s) of the messages stamped after wall time ``after``."""
    return np.array([t_wall - seconds_from_stamp(m.header.stamp) for t_wall, m in probe.messages_wall[topic]
                     if seconds_from_stamp(m.header.stamp) > after])


def measure_latency(rate: float, duration: float, warmup: float) -> None:
    robot = load_robot_config(config_file("robot.yaml"))
    layout = load_drive_layout(config_file("drives.yaml"), robot.actuator_names)
    with RosGraph([WheelOdometry, ArmJointState], {"control_rate": rate}) as g:
        g.probe.record_wall("/odom", Odometry)
        g.probe.record_wall("/joint_states", JointState)
        stop = threading.Event()
        steady_from = time.time() + warmup
        send_feedback(g.channels, layout, rate, duration + warmup, stop)
        time.sleep(0.2)
        print(f"\nlatency, CAN frame timestamp -> message callback in another node of the process ({rate:.0f} Hz, "
              f"{duration:.0f} s after {warmup:.0f} s of DDS discovery warm-up):")
        for topic in ("/odom", "/joint_states"):
            lat = latencies(g.probe, topic, steady_from) * 1e3
            median, p99 = np.median(lat), np.percentile(lat, 99)
            print(f"  {topic:14s} n={lat.size:5d}  median {median:6.3f} ms  p99 {p99:6.3f} ms  max {lat.max():6.3f} ms")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=float, default=250.0, help="feedback rate for the latency run (Hz)")
    parser.add_argument("--duration", type=float, default=10.0, help="latency run length (s)")
    parser.add_argument("--warmup", type=float, default=1.0, help="discovery warm-up left out of the figures (s)")
    args = parser.parse_args(argv)
    print_bus_loads([100.0, 250.0, 280.0, 300.0, 500.0])
    measure_latency(args.rate, args.duration, args.warmup)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
