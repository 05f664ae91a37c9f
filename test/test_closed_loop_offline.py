"""The control loop without ROS: the paper's gains need a short loop latency (what config/sim.yaml relies on)."""
from __future__ import annotations

import numpy as np

from mobmanip_ros.core.sliding_mode import SlidingModeGains
from mobmanip_ros.sim.closed_loop import OfflineLoop, fake_hardware_plant, make_controller

FAR_GOAL = np.array([2.29, 0.13, 0.74])     # 1.5 m ahead of the start TCP
SIM_GAINS = SlidingModeGains(alpha=8.0, beta=8.0, k0=15.0, kp=15.0, boundary_layer=1.0, epsilon=0.01)


def far_run(robot_config, gains, rate, delay):
    controller, _ = make_controller("hybrid", robot_config, gains)
    loop = OfflineLoop(robot_config, controller, fake_hardware_plant(), rate=rate, delay=delay)
    log = loop.run([FAR_GOAL], duration_per_goal=20.0).arrays()
    settled = log["time"] > log["time"][-1] - 1.0
    return log, np.abs(log["joint_error"][log["time"] > 1.0][:, 4:]).max(), \
        np.linalg.norm(log["tcp_true"][settled] - FAR_GOAL, axis=1).max()


def test_paper_gains_track_tightly_with_a_short_loop(robot_config) -> None:
    log, joint_error, tcp_error = far_run(robot_config, SlidingModeGains(), rate=250.0, delay=0.002)
    assert log["state"][-1] == "reached"
    assert tcp_error < 0.005 and joint_error < 0.02, (tcp_error, joint_error)
    assert np.linalg.norm(log["base_true"][-1][:2]) > 1.0


def test_paper_gains_degrade_at_the_single_process_latency_and_sim_gains_do_not(robot_config) -> None:
    # 100 Hz with 10 ms feedback-to-torque latency: what the one-process sim measures (docs/performance.md).
    _, paper_joint, _ = far_run(robot_config, SlidingModeGains(boundary_layer=1.0, epsilon=0.01), 100.0, 0.010)
    log, sim_joint, sim_tcp = far_run(robot_config, SIM_GAINS, 100.0, 0.010)
    assert log["state"][-1] == "reached" and sim_tcp < 0.005
    assert sim_joint < paper_joint, (sim_joint, paper_joint)
