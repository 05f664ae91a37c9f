"""Launch-free test harness: nodes of the stack in this process, on virtual CAN, with a private DDS domain.

``RosGraph`` starts the chosen nodes in their own rclpy context (unique
ROS_DOMAIN_ID, loopback discovery) on an executor thread, plus a ``Probe`` node
that records topics and calls services; it tears everything down on exit.
"""
from __future__ import annotations

import itertools
import os
import threading
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import can
import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.hardware.feedback import FeedbackTracker, JointSample
from mobmanip_ros.hardware.protocol import AxisState, CanSimpleCodec

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
_domains = itertools.count((os.getpid() % 40) * 2 + 10)
_channels = itertools.count()


def unique_channels() -> dict[str, str]:
    """Virtual-bus channel names no other graph in this process uses."""
    n = next(_channels)
    return {"can_interface": "virtual", "wheel_bus_channel": f"test_wheels_{os.getpid()}_{n}",
            "arm_bus_channel": f"test_arm_{os.getpid()}_{n}"}


class Probe(Node):
    """Records every message of the subscribed topics (with arrival time) and calls services."""

    def __init__(self, context: rclpy.Context) -> None:
        super().__init__("test_probe", context=context)
        self.messages: dict[str, list[tuple[float, Any]]] = defaultdict(list)
        self._lock = threading.Lock()

    def record(self, topic: str, msg_type: type) -> None:
        def store(msg: Any) -> None:
            with self._lock:
                self.messages[topic].append((time.monotonic(), msg))
        self.create_subscription(msg_type, topic, store, 50)

    def latest(self, topic: str) -> Any:
        with self._lock:
            return self.messages[topic][-1][1] if self.messages[topic] else None

    def since(self, topic: str, t0: float) -> list[Any]:
        with self._lock:
            return [m for t, m in self.messages[topic] if t >= t0]

    def call(self, srv_type: type, name: str, request: Any, timeout: float = 5.0) -> Any:
        client = self.create_client(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {name} not available")
        future = client.call_async(request)
        deadline = time.monotonic() + timeout
        while not future.done():
            if time.monotonic() > deadline:
                raise TimeoutError(f"service {name} did not answer")
            time.sleep(0.01)
        return future.result()


class RosGraph:
    """Context manager: ``with RosGraph([FakeHardware, WheelOdometry], params) as g: ...``."""

    def __init__(self, factories: list[type[Node]], params: dict[str, Any] | None = None,
                 per_node: dict[str, dict[str, Any]] | None = None) -> None:
        self.channels = unique_channels()
        self._factories = factories
        self._params = {**self.channels, **(params or {})}
        self._per_node = per_node or {}
        self.nodes: dict[str, Node] = {}

    def __enter__(self) -> RosGraph:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=next(_domains) % 200)
        self.executor = SingleThreadedExecutor(context=self.context)
        try:
            for factory in self._factories:
                node = factory(context=self.context, parameter_overrides=self.overrides_for(factory.NODE_NAME))
                self.nodes[node.get_name()] = node
        except Exception:
            self.__exit__(None, None, None)
            raise
        self.probe = Probe(self.context)
        for node in [*self.nodes.values(), self.probe]:
            self.executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        return self

    def overrides_for(self, name: str) -> list[Parameter]:
        values = {**self._params, **self._per_node.get(name, {})}
        return [Parameter(k, value=v) for k, v in values.items()]

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - context shut down under the executor
            pass

    def __exit__(self, *exc: object) -> None:
        for node in self.nodes.values():
            node.destroy_node()
        if hasattr(self, "probe"):
            self.probe.destroy_node()
        self.context.try_shutdown()
        if hasattr(self, "executor"):
            self.executor.shutdown(timeout_sec=2.0)
        if hasattr(self, "_thread"):
            self._thread.join(timeout=5.0)

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.01)


class BusDriver:
    """Test stand-in for a controller on one virtual bus: enables the drives, then sends
    ``control(t, sample)`` joint torques every period from its own thread (sample: latest feedback or None)."""

    def __init__(self, channel: str, drives: tuple, control: Callable[[float, JointSample | None], np.ndarray],
                 rate: float = 250.0) -> None:
        self.codec = CanSimpleCodec()
        self.drives = drives
        self.tracker = FeedbackTracker(drives, self.codec)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.control, self.period = control, 1.0 / rate
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def send(self, frame: tuple[int, bytes]) -> None:
        self.bus.send(can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False))

    def __enter__(self) -> BusDriver:
        for d in self.drives:
            self.send(self.codec.encode_controller_mode(d.node_id))
            self.send(self.codec.encode_axis_state(d.node_id, AxisState.CLOSED_LOOP_CONTROL))
        self.t0 = time.monotonic()
        self._thread.start()
        return self

    def _run(self) -> None:
        sample = None
        next_tick = time.monotonic()
        while not self._stop.is_set():
            while (msg := self.bus.recv(timeout=0.0)) is not None:
                if self.tracker.ingest(msg.arbitration_id, bytes(msg.data), msg.timestamp):
                    sample = self.tracker.take_sample()
            torques = self.control(time.monotonic() - self.t0, sample)
            for d, torque in zip(self.drives, torques, strict=True):
                self.send(self.codec.encode_torque(d.node_id, d.motor_torque(float(torque))))
            next_tick += self.period
            time.sleep(max(0.0, next_tick - time.monotonic()))

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for d in self.drives:
            self.send(self.codec.encode_axis_state(d.node_id, AxisState.IDLE))
        self.bus.shutdown()


def wheel_twist_tracker(mecanum: MecanumKinematics, twist_of_time: Callable[[float], np.ndarray],
                        gain: float = 3.0) -> Callable[[float, JointSample | None], np.ndarray]:
    """A wheel-rate P controller following a body-twist profile (for BusDriver on the wheel bus)."""
    def control(t: float, sample: JointSample | None) -> np.ndarray:
        rates = np.zeros(4) if sample is None else sample.velocity
        return gain * (mecanum.wheel_rates(twist_of_time(t)) - rates)
    return control
