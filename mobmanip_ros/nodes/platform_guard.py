"""``platform_guard``: stops the platform when the controller stalls or dies (``control.platform_guard``).

Its own process on the robot, on the wheel bus only, so that it lives on when the controller does not. It starts
watching at once (no lifecycle: a guard that waits to be activated guards nothing), takes the wheels over when
the host's commands stop for ``silence`` s while they are armed, ramps them to rest at ``deceleration`` and
idles them. /diagnostics says whether it watches, stops or has stopped, and how often it took over.
"""
from __future__ import annotations

import threading
import time

import can
from rclpy.node import Node

from mobmanip_ros.control.periodic import PeriodicThread
from mobmanip_ros.control.platform_guard import STOPPING, WATCHING, PlatformGuard
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.bus import listen, open_bus, send_frames
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.protocol import MessageId
from mobmanip_ros.ros import diagnostics
from mobmanip_ros.ros.parameters import CAN_SPECS, ParameterSpec, config_path, declare

SPECS = [spec for spec in CAN_SPECS if spec.name != "arm_bus_channel"] + [
    ParameterSpec("silence", 0.06, "s without a host command to the armed wheels before the guard stops them: "
                  "above the controller's max_state_age (it brakes by itself first), below the drives' "
                  "command_timeout (they would idle and coast)", 0.005, 10.0),
    ParameterSpec("deceleration", 12.0, "wheel deceleration of the guard's stop (rad/s^2; 1 m/s^2 at the rim)",
                  0.1, 1000.0),
    ParameterSpec("diagnostics_rate", 2.0, "rate of /diagnostics (Hz)", 0.1, 100.0),
    ParameterSpec("check_rate", 250.0, "rate of the guard's check and of its ramp's setpoints (Hz)", 10.0, 2000.0),
]
WATCHED = (MessageId.HEARTBEAT, MessageId.GET_ENCODER_ESTIMATES, MessageId.SET_INPUT_TORQUE, MessageId.SET_INPUT_VEL,
           MessageId.SET_AXIS_STATE, MessageId.SET_CONTROLLER_MODE, MessageId.CLEAR_ERRORS, MessageId.ESTOP)
"""The frames the guard judges by: the drives' state and rates, and the host's commands."""


class PlatformGuardNode(Node):
    NODE_NAME = "platform_guard"

    def __init__(self, **kwargs) -> None:
        super().__init__(self.NODE_NAME, **kwargs)
        p = self.params = declare(self, SPECS)
        robot = load_robot_config(config_path(p["robot_config"], "robot.yaml"))
        layout = load_drive_layout(config_path(p["drives_config"], "drives.yaml"), robot.actuator_names)
        if not p["silence"] < layout.command_timeout:
            self.get_logger().warning(f"silence {p['silence']} s is not below the drives' command_timeout "
                                      f"({layout.command_timeout} s): they idle and coast before the guard acts")
        self.guard = PlatformGuard(layout.on_bus("wheels"), p["silence"], p["deceleration"])
        self._lock = threading.Lock()
        self._bus = open_bus(p["can_interface"], p["wheel_bus_channel"], layout.bitrate, message_ids=WATCHED)
        self._batch: list[tuple[int, bytes, float, bool, bool, bool]] = []
        self._listener = listen({"wheels": self._bus}, self._on_frame, self._failed, self._on_batch)
        self._ticker = PeriodicThread(1.0 / p["check_rate"], self._tick, self._failed, "platform guard")
        self._ticker.start()
        self._diagnostics_pub = diagnostics.publisher(self)
        self.create_timer(1.0 / p["diagnostics_rate"], self._publish_diagnostics)
        self.context.on_shutdown(self._close)

    def _on_frame(self, _bus: str, msg: can.Message) -> None:
        """A frame of this wake-up's batch (the receive thread's alone until ``_on_batch``)."""
        self._batch.append((msg.arbitration_id, bytes(msg.data), time.monotonic(), msg.is_extended_id,
                            msg.is_remote_frame, msg.is_error_frame))

    def _on_batch(self) -> None:
        """All that waited on the bus (up to the listener's MAX_BATCH, 1024 frames), taken at
        once: the check never sees the drives' frames of a backlog without the host's commands queued beside
        them (after a stall of this process, that was a silent host and a false takeover)."""
        batch, self._batch = self._batch, []
        with self._lock:
            for can_id, data, arrival, extended, remote, error in batch:
                self.guard.ingest(can_id, data, arrival, is_extended=extended, is_remote=remote, is_error_frame=error)

    def _tick(self) -> None:
        with self._lock:
            was, frames = self.guard.state, self.guard.tick(time.monotonic())
        if frames:
            send_frames(self._bus, frames)      # a failure goes to _failed; the next period tries again
        if was == WATCHING and self.guard.state == STOPPING:
            self.get_logger().error("no command to the armed wheels for "
                                    f"{self.params['silence']} s: the controller stalled or died; stopping the "
                                    "platform (the controller faults when it sees this)")

    def _failed(self, exc: Exception) -> None:
        self.get_logger().error(f"platform guard: {exc!r}", throttle_duration_sec=1.0)

    def _publish_diagnostics(self) -> None:
        with self._lock:
            state, takeovers = self.guard.state, self.guard.takeovers
        level = diagnostics.OK if state == WATCHING else diagnostics.ERROR
        status = diagnostics.status(diagnostics.task_name(self, "wheels"), level, state, takeovers=takeovers)
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), status))

    def _close(self) -> None:
        self._ticker.stop()
        self._listener.stop()
        self._bus.shutdown()


def main(args: list[str] | None = None) -> None:
    from mobmanip_ros.ros.spin import spin_nodes
    raise SystemExit(spin_nodes(args, PlatformGuardNode))


if __name__ == "__main__":
    main()
