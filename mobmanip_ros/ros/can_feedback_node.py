"""Base of the nodes that turn one bus's drive feedback into ROS state (wheel odometry, arm joint state).

Managed (``ros.managed``): configure opens the bus and starts decoding (freshness and /diagnostics from
then on), activate starts publishing the state topics (lifecycle publishers), deactivate stops it, cleanup
closes the bus. The bus's receive thread decodes every feedback frame as it arrives (the bus filters
out the rest) and hands each
complete sample to ``on_sample`` (publishing from that thread keeps the
frame-to-message latency low). A timer checks freshness: a drive whose encoder
frames stop for ``stale_timeout`` makes the node report STALE, and no sample is
published until every drive reports again. Implausible encoder estimates
are rejected by the tracker against the joints' velocity limits (robot.yaml).
``/diagnostics`` carries the bus health (frames, rejected frames by reason, frames ignored (valid, but
another consumer's: commands, other nodes' ids), re-baselined,
stale and faulted drives) and the loop health of the samples against ``control_rate``
(``control.loop_health``; WARN when the rate is missed and nothing worse applies).
"""
from __future__ import annotations

import threading
import time

import can

from mobmanip_ros.control.loop_health import LoopMonitor
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.bus import BusListener, listen, open_bus
from mobmanip_ros.hardware.bus_load import check_bus_load
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.feedback import FeedbackTracker, JointSample, joint_velocity_limits
from mobmanip_ros.hardware.protocol import CanSimpleCodec, MessageId
from mobmanip_ros.ros import diagnostics
from mobmanip_ros.ros.managed import ManagedNode
from mobmanip_ros.ros.parameters import CAN_SPECS, ParameterSpec, config_path, declare

FEEDBACK_SPECS = [
    ParameterSpec("stale_timeout", 0.05, "feedback older than this (s) is stale", 0.001, 10.0),
    ParameterSpec("diagnostics_rate", 5.0, "rate of freshness checks and /diagnostics (Hz)", 0.1, 100.0),
]


FEEDBACK_MESSAGES = (MessageId.GET_ENCODER_ESTIMATES, MessageId.GET_IQ, MessageId.HEARTBEAT)
"""What the node decodes: not woken for the host's commands (a third of an arm bus period's frames)."""


class CanFeedbackNode(ManagedNode):
    """Reads the feedback of the drives on ``bus`` ("wheels" or "arm")."""

    def __init__(self, name: str, bus: str, extra_specs: list[ParameterSpec], **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.params = declare(self, CAN_SPECS + FEEDBACK_SPECS + extra_specs)
        self.robot = load_robot_config(config_path(self.params["robot_config"], "robot.yaml"))
        layout = load_drive_layout(config_path(self.params["drives_config"], "drives.yaml"),
                                   self.robot.actuator_names)
        for warning in check_bus_load(layout, self.params["control_rate"]):
            self.get_logger().warning(warning)
        self.bus_name = bus
        drives = layout.on_bus(bus)
        self.tracker = FeedbackTracker(drives, CanSimpleCodec(), joint_velocity_limits(self.robot, drives),
                                       feedback_period=1.0 / self.params["control_rate"])
        self._loop = LoopMonitor(self.params["control_rate"])
        self._reported = self.tracker.health()   # counters at the previous /diagnostics
        self._channel = self.params["wheel_bus_channel" if bus == "wheels" else "arm_bus_channel"]
        self._bitrate = layout.bitrate
        self._bus: can.BusABC | None = None
        self._stale: list[str] = [d.joint for d in self.tracker.drives]
        self._callback_errors = 0
        self._lock = threading.Lock()
        self._diagnostics_pub = diagnostics.publisher(self)
        self.create_timer(1.0 / self.params["diagnostics_rate"], self._check_health)
        self._listener: BusListener | None = None
        self.context.on_shutdown(self._stop_listening)  # no publishing into a context that is gone

    def configure(self) -> None:
        self._bus = open_bus(self.params["can_interface"], self._channel, self._bitrate,
                             message_ids=FEEDBACK_MESSAGES)
        self._listener = listen({self.bus_name: self._bus}, self._on_frame, self._receive_failed)

    def cleanup(self) -> None:
        self._stop_listening()
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _stop_listening(self) -> None:
        if self._listener is not None:
            self._listener.stop()
            self._listener = None

    def on_sample(self, sample: JointSample) -> None:
        """Publish one complete sample (subclasses)."""
        raise NotImplementedError

    def _receive_failed(self, exc: Exception) -> None:
        self.get_logger().error(f"{self.bus_name} CAN receive failed: {exc!r}", throttle_duration_sec=1.0)

    def _on_frame(self, _bus: str, msg: can.Message) -> None:
        try:
            if self.tracker.ingest(msg.arbitration_id, bytes(msg.data), msg.timestamp,
                                   is_extended=msg.is_extended_id, is_remote=msg.is_remote_frame,
                                   is_error_frame=msg.is_error_frame):
                with self._lock:
                    self.on_sample(self.tracker.take_sample())
                self._loop.tick()
        except Exception as exc:  # noqa: BLE001 - the receive thread must survive any bad frame
            self._callback_errors += 1
            self.get_logger().error(f"feedback frame 0x{msg.arbitration_id:x} failed: {exc!r}",
                                    throttle_duration_sec=1.0)

    def _check_health(self) -> None:
        if self._bus is None:
            return                      # unconfigured: no bus to report on
        stale = self.tracker.stale_drives(time.time(), self.params["stale_timeout"])
        if stale and not self._stale:
            self.get_logger().warning(f"{self.bus_name} feedback stale: {', '.join(stale)}")
        elif self._stale and not stale:
            self.get_logger().info(f"{self.bus_name} feedback fresh again")
        self._stale = stale
        health = self.tracker.health()
        faults = self.tracker.drive_faults()
        loop = self._loop.report()
        rejected = sum(health.rejected.values())
        new_rejected = health.rejected - self._reported.rejected
        rebaselined = sorted(health.rebaselined - self._reported.rebaselined)
        self._reported = health
        if new_rejected:
            self.get_logger().warning(f"{self.bus_name} feedback rejected: "
                                      + ", ".join(f"{n} {r}" for r, n in sorted(new_rejected.items())),
                                      throttle_duration_sec=1.0)
        if rebaselined:
            self.get_logger().warning(f"{self.bus_name} feedback re-baselined after a position discontinuity "
                                      f"(drive reboot?): {', '.join(rebaselined)}")
        if stale:
            level, message = diagnostics.STALE, f"no feedback from {', '.join(stale)}"
        elif faults:
            level, message = diagnostics.ERROR, "; ".join(faults)
        elif new_rejected or rebaselined or self._callback_errors or loop.missing:
            level = diagnostics.WARN
            message = "; ".join(part for part in (
                f"{sum(new_rejected.values())} frames rejected" if new_rejected else "",
                f"re-baselined {', '.join(rebaselined)}" if rebaselined else "",
                f"{self._callback_errors} callback errors" if self._callback_errors else "",
                loop.summary() if loop.missing else "") if part)
        else:
            level, message = diagnostics.OK, "feedback fresh"
        values = {f"rejected_{k}": v for k, v in sorted(health.rejected.items())}
        values.update({f"rebaselined_{k}": v for k, v in sorted(health.rebaselined.items())})
        values.update(loop.values())
        self._diagnostics_pub.publish(diagnostics.array(self.get_clock().now().to_msg(), diagnostics.status(
            diagnostics.task_name(self, f"CAN {self.bus_name}"), level, message, hardware_id=self._channel,
            frames=health.frames, rejected=rejected, ignored=health.ignored, stale_drives=",".join(stale),
            faults=";".join(faults),
            callback_errors=self._callback_errors, **values)))
