"""``excitation_player``: plays an excitation trajectory (Eq. 33-34) on the arm as /whole_body/reference.

The wheels are held where they were; the arm starts at rest at ``q_init`` (Eq. 33), runs ``periods``
periods of the Fourier series in ``excitation_file`` (written by the ``excite`` tool), and holds
``q_init`` afterwards. Run it instead of task_arbitration, with the controller in a smooth mode (pid):
sliding-mode chatter in the torques spoils the identification.
"""
from __future__ import annotations

import time

import numpy as np
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.core.identification.excitation import load_excitation
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.ros import conversions, topics
from mobmanip_ros.ros.parameters import ParameterSpec, config_path, declare
from mobmanip_ros.ros.state_cache import StateCache

SPECS = [
    ParameterSpec("robot_config", "", "robot description YAML; empty: the package's config/robot.yaml"),
    ParameterSpec("control_rate", 250.0, "reference rate (Hz)", 1.0, 2000.0),
    ParameterSpec("excitation_file", "", "excitation YAML (a, b, omega, q_init) written by the excite tool"),
    ParameterSpec("periods", 1, "periods of the excitation to play", 1, 100),
    ParameterSpec("start_delay", 1.0, "s at rest at q_init before the excitation starts", 0.0, 60.0),
]


class ExcitationPlayer(Node):
    NODE_NAME = "excitation_player"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.params = declare(self, SPECS)
        if not p["excitation_file"]:
            raise ValueError("excitation_player: set excitation_file (the excite tool writes one)")
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        self.names = robot.actuator_names
        self.trajectory = load_excitation(p["excitation_file"])
        self.state = StateCache(self, robot.platform.wheel_names, robot.arm.joint_names)
        self._wheels: np.ndarray | None = None
        self._t0: float | None = None
        self._references = conversions.ReferenceStream(self.names)
        self._pub = self.create_publisher(JointTrajectory, topics.REFERENCE, 10)
        self.create_timer(1.0 / p["control_rate"], self._step)

    @property
    def finished(self) -> bool:
        return self._t0 is not None and self.elapsed() > self.params["periods"] * self.trajectory.period

    def elapsed(self) -> float:
        return 0.0 if self._t0 is None else time.monotonic() - self._t0 - self.params["start_delay"]

    def _step(self) -> None:
        if self._wheels is None:
            actuators = self.state.actuators()
            if actuators is None:
                return
            self._wheels, self._t0 = actuators[0][:4], time.monotonic()
        t = self.elapsed()
        if 0.0 <= t <= self.params["periods"] * self.trajectory.period:
            q, qd, qdd = (x[0] for x in self.trajectory.sample(t))
        else:
            q, qd, qdd = self.trajectory.q_init, np.zeros(6), np.zeros(6)
        self._pub.publish(self._references.message(
            self.get_clock().now().to_msg(), np.concatenate([self._wheels, q]),
            np.concatenate([np.zeros(4), qd]), np.concatenate([np.zeros(4), qdd])))


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, ExcitationPlayer))


if __name__ == "__main__":
    main()
