"""In-process composition of nodes: a private rclpy context and DDS domain, an executor thread, a probe.

Used by the launch-free test harness, the mission tool and the benchmarks.
``RosGraph`` starts node classes (each with a ``NODE_NAME``) in their own
context with a ROS_DOMAIN_ID reserved on this machine (``ros/domains.py``) and loopback-only discovery, on virtual CAN
channels no other graph in the process uses, plus a ``Probe`` node that
records topics and calls services; it takes the managed nodes to their ``initial_state`` as the executables
do (``ros.managed.bring_up``) and tears everything down on exit.
"""
from __future__ import annotations

import gc
import itertools
import os
import sys
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.activation import ServiceClients
from mobmanip_ros.ros.domains import DomainReservation
from mobmanip_ros.ros.managed import ACTIVE, INITIAL_STATE_SPEC, bring_up
from mobmanip_ros.ros.parameters import ParameterSpec, flattened

GIL_SWITCH_INTERVAL = 2e-4
"""s. CPython hands the GIL to a waiting thread after 5 ms by default; with the CAN notifier threads and the
executor in one process that alone adds milliseconds to the feedback-to-torque path (measured: 9.4 -> 7.1 ms)."""
_channels = itertools.count()
DISCOVERY_RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"


def unique_channels() -> dict[str, str]:
    """Virtual-bus channel names no other graph in this process uses."""
    n = next(_channels)
    return {"can_interface": "virtual", "wheel_bus_channel": f"graph_wheels_{os.getpid()}_{n}",
            "arm_bus_channel": f"graph_arm_{os.getpid()}_{n}"}


class Probe(Node):
    """Records every message of the subscribed topics (with arrival time) and calls services."""

    def __init__(self, context: rclpy.Context) -> None:
        super().__init__("probe", context=context)
        self.messages: dict[str, list[tuple[float, Any]]] = defaultdict(list)
        self.messages_wall: dict[str, list[tuple[float, Any]]] = defaultdict(list)
        self._lock = threading.Lock()
        self._service_clients = ServiceClients(self)

    def record(self, topic: str, msg_type: type) -> None:
        """Keep every message of ``topic`` with its monotonic arrival time."""
        def store(msg: Any) -> None:
            with self._lock:
                self.messages[topic].append((time.monotonic(), msg))
        self.create_subscription(msg_type, topic, store, 50)

    def record_wall(self, topic: str, msg_type: type) -> None:
        """Keep every message of ``topic`` with its wall-clock arrival time (to compare with header stamps)."""
        def store(msg: Any) -> None:
            with self._lock:
                self.messages_wall[topic].append((time.time(), msg))
        self.create_subscription(msg_type, topic, store, 50)

    def latest(self, topic: str) -> Any:
        with self._lock:
            return self.messages[topic][-1][1] if self.messages[topic] else None

    def since(self, topic: str, t0: float) -> list[Any]:
        with self._lock:
            return [m for t, m in self.messages[topic] if t >= t0]

    def call(self, srv_type: type, name: str, request: Any, timeout: float = 5.0) -> Any:
        """``request`` to service ``name`` (one client per service, kept: ``ServiceClients``): its answer, or
        TimeoutError."""
        client = self._service_clients.get(srv_type, name)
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
                 per_node: dict[str, dict[str, Any]] | None = None, domain_id: int | None = None) -> None:
        self.channels = unique_channels()
        self._domain = DomainReservation()
        self.domain_id = domain_id          # None: reserved when the graph starts
        self._factories = factories
        # The graph's own channels win over any params file's: two graphs in one process never share a bus, and
        # other hosts in a test can join this one's.
        # A test graph comes up active (drives first, ``bring_up``) unless the test asks for another state.
        self._params = {INITIAL_STATE_SPEC.name: ACTIVE, **(params or {}), **self.channels}
        self._per_node = per_node or {}
        self.nodes: dict[str, Node] = {}

    def __enter__(self) -> RosGraph:
        sys.setswitchinterval(GIL_SWITCH_INTERVAL)
        # A full garbage collection scans every live object with the GIL held: in a long-lived process
        # (a test session, a mission) that pause grows past the feedback's stale limit. Collect now and
        # freeze what exists, so later collections only scan what the graph itself allocates.
        gc.collect()
        gc.freeze()
        # A graph is a simulation on this machine: its discovery stays on loopback. The variable is what rcl and
        # the middleware read while the context and its participant are made; it is put back as it was once
        # the graph's nodes exist, so the process's environment (and anything else in it) is unchanged.
        self._discovery_range = os.environ.get(DISCOVERY_RANGE)
        os.environ[DISCOVERY_RANGE] = "LOCALHOST"
        if self.domain_id is None:
            self.domain_id = self._domain.acquire()
        self.context = rclpy.Context()
        try:
            rclpy.init(context=self.context, domain_id=self.domain_id)
            self.executor = SingleThreadedExecutor(context=self.context)
            for factory in self._factories:
                node = factory(context=self.context, parameter_overrides=self.overrides_for(factory.NODE_NAME))
                self.nodes[node.get_name()] = node
            failure = bring_up(list(self.nodes.values()))
            if failure is not None:
                raise RuntimeError(failure)
        except Exception:
            self._restore_discovery_range()
            self.__exit__(None, None, None)
            raise
        self.probe = Probe(self.context)
        for node in [*self.nodes.values(), self.probe]:
            self.executor.add_node(node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        self._restore_discovery_range()
        return self

    def _restore_discovery_range(self) -> None:
        if self._discovery_range is None:
            os.environ.pop(DISCOVERY_RANGE, None)
        else:
            os.environ[DISCOVERY_RANGE] = self._discovery_range

    def overrides_for(self, name: str) -> list[Parameter]:
        values = {**self._params, **self._per_node.get(name, {})}
        return [Parameter(k, value=v) for k, v in values.items()]

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - context shut down under the executor
            pass

    def __exit__(self, *exc: object) -> None:
        if hasattr(self, "executor"):
            self.executor.shutdown(timeout_sec=2.0)
        if hasattr(self, "_thread"):
            self._thread.join(timeout=5.0)
        for node in reversed(list(self.nodes.values())):
            node.destroy_node()
        if hasattr(self, "probe"):
            self.probe.destroy_node()
        self.context.try_shutdown()
        self._domain.release()
        gc.unfreeze()

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what}")
            time.sleep(0.01)


def params_from_file(path: str, overrides: dict[str, Any] | None = None) -> tuple[dict[str, Any], dict[str, dict]]:
    """(parameters for every node, per-node parameters) of a ROS params file (``/**`` and node sections, a
    node's key its name in any namespace, ``/**/name``, or just ``name``; nested groups as dotted names), with
    ``overrides`` applied to every node on top."""
    import yaml

    data = yaml.safe_load(Path(path).read_text()) or {}
    common = flattened((data.get("/**") or {}).get("ros__parameters", {}))
    per_node = {name.rsplit("/", 1)[-1]: flattened(section.get("ros__parameters", {}))
                for name, section in data.items() if name != "/**"}
    common.update(overrides or {})
    for section in per_node.values():
        section.update(overrides or {})
    return common, per_node


def deployed_parameters(node: str, specs: Sequence[ParameterSpec] = ()) -> dict[str, Any]:
    """``node``'s parameters as the node reads them from the package alone: its declared defaults (``specs``),
    then config/<node>.yaml's (what the offline assembly of a node, ``sim.supervised_loop``, is given)."""
    common, per_node = params_from_file(str(config_file(f"{node}.yaml")))
    return {spec.name: spec.default for spec in specs} | common | per_node[node]
