"""``ros2 run mobmanip_ros mobmanip_bench_identification``: recording and identification figures (a benchmark,
not a test).

1. Recorder throughput for /joint_states-sized messages (10 joints), and its CPU cost at the stack's rates.
2. Identification time for the paper's 500 samples x 6 joints.
3. cond(W) of the optimised excitation against random Fourier trajectories within the same limits.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.design import ACCELERATION, RANGE
from mobmanip_ros.core.identification.estimation import base_parameters, stacked_regressor
from mobmanip_ros.core.identification.excitation import FourierExcitation, optimise_excitation, scaled_to_limits
from mobmanip_ros.core.identification.pipeline import identify
from mobmanip_ros.core.models import nominal_arm
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.recording.bag_writer import BagWriter
from mobmanip_ros.resources import config_file

STACK_MESSAGES_PER_SECOND = 6 * 250
"""Six topics at the 250 Hz control rate (docs/architecture.md)."""


def recorder(count: int) -> None:
    msg = JointState(name=[f"joint_{i}" for i in range(10)], position=list(np.arange(10.0)),
                     velocity=list(np.arange(10.0)), effort=list(np.arange(10.0)))
    data = serialize_message(msg)
    with tempfile.TemporaryDirectory() as tmp:
        writer = BagWriter(Path(tmp) / "bag")
        writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(count):
            writer.write("/joint_states", data, 1_000_000_000 + k * 4_000_000)   # 250 Hz log times
        writer.close()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        size = sum(f.stat().st_size for f in (Path(tmp) / "bag").glob("*.mcap"))
    per_message = cpu / count
    print(f"1. recorder (BagWriter, zstd chunks, {len(data)} B messages): {count / wall:,.0f} messages/s, "
          f"{count * len(data) / wall / 1e6:.1f} MB/s in, {size / count:.1f} B/message on disk")
    print(f"   CPU {1e6 * per_message:.1f} us/message: {100 * per_message * STACK_MESSAGES_PER_SECOND:.1f} % of "
          f"a core at the stack's {STACK_MESSAGES_PER_SECOND} messages/s (the node adds rclpy's delivery)")


def identification_time(arm: ArmDynamics, home: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    traj = scaled_to_limits(FourierExcitation.from_free(rng.normal(size=48), 6, 5, 0.2 * np.pi, home), RANGE,
                            np.full(6, 1.5), ACCELERATION)
    t = np.linspace(0, traj.period, 500)
    q, qd, qdd = traj.sample(t)
    tau = np.array([arm.inverse_dynamics(*x) for x in zip(q, qd, qdd, strict=True)])
    times = []
    for _ in range(3):
        start = time.perf_counter()
        identify(t, q, tau, arm, max_condition=1e9)
        times.append(time.perf_counter() - start)
    print(f"2. identification of 500 samples x 6 joints (base parameters, 9 alignment fits, OLS + WLS): "
          f"median {np.median(times):.2f} s")


def conditioning(arm: ArmDynamics, velocity_limit: np.ndarray, home: np.ndarray) -> None:
    base = base_parameters(arm)
    grid = np.linspace(0, 10, 60)

    def cond(traj: FourierExcitation) -> float:
        return float(np.linalg.cond(base.reduce(stacked_regressor(arm, *traj.sample(grid)))))

    rng = np.random.default_rng(1)
    random = [cond(scaled_to_limits(FourierExcitation.from_free(rng.normal(size=48), 6, 5, 0.2 * np.pi, home),
                                    RANGE, velocity_limit, ACCELERATION)) for _ in range(20)]
    _, optimised = optimise_excitation(cond, 6, home, RANGE, velocity_limit, ACCELERATION, candidates=40)
    print(f"3. cond(W): optimised {optimised:.0f}; random Fourier trajectories at the same limits median "
          f"{np.median(random):.0f} (best {np.min(random):.0f}, worst {np.max(random):.0f})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=50_000)
    args = parser.parse_args(argv)
    robot = load_robot_config(config_file("robot.yaml"))
    arm = nominal_arm(robot)
    recorder(args.messages)
    identification_time(arm, robot.arm.home_posture)
    conditioning(arm, 0.5 * robot.arm.velocity_limit, robot.arm.home_posture)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
