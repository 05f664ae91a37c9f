"""Bringing the stack's managed nodes to active over their lifecycle services, drives first.

What ``ros2 lifecycle set <node> activate`` does by hand (and nav2's lifecycle manager on other robots):
the launcher, the mission, the stack tests and the ``activate`` executable use it. Each node is configured
if it is still unconfigured, then activated, in ``MANAGED`` order: the drives answer before anything reads
them, and the controller, which arms them, comes last. Service names are relative, so a caller in a
namespace (``activate --ros-args -r __ns:=/robot1``) activates that robot's nodes.
"""
from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

MANAGED = ("fake_hardware", "wheel_odometry", "arm_joint_state", "hybrid_controller")
"""The managed nodes in activation order (the reverse of what depends on what)."""
Call = Callable[[type, str, Any, float], Any]
"""``call(service_type, name, request, timeout) -> response`` (e.g. ``ros.graph.Probe.call``)."""
POLL = 0.1


class ActivationError(RuntimeError):
    """A node could not be brought to active: which one and why."""


def lifecycle_state(call: Call, node: str, timeout: float = 5.0) -> str:
    return call(GetState, f"{node}/get_state", GetState.Request(), timeout).current_state.label


def change_state(call: Call, node: str, transition: int, timeout: float = 10.0) -> bool:
    return call(ChangeState, f"{node}/change_state", ChangeState.Request(transition=Transition(id=transition)),
                timeout).success


def activate_in_order(call: Call, nodes: Sequence[str] = MANAGED, timeout: float = 30.0,
                      check: Callable[[], None] = lambda: None) -> None:
    """Every one of ``nodes`` (names relative to the caller, or absolute) configured if needed, then active, in
    order; ``check()`` runs while waiting (it raises if, say, a process died). Raises ActivationError."""
    deadline = time.monotonic() + timeout
    for node in nodes:
        while True:
            check()
            left = deadline - time.monotonic()
            if left <= 0:
                raise ActivationError(f"{node}: not active within {timeout} s")
            try:
                state = lifecycle_state(call, node, min(left, 5.0))
            except TimeoutError:
                continue                  # not up yet (imports and configure take seconds)
            if state == "active":
                break
            step = {"unconfigured": Transition.TRANSITION_CONFIGURE, "inactive": Transition.TRANSITION_ACTIVATE}
            if state not in step:
                time.sleep(POLL)          # in a transition, or finalized (then the deadline says so)
                continue
            try:
                accepted = change_state(call, node, step[state], min(max(left, 1.0), 10.0))
            except TimeoutError as exc:
                raise ActivationError(f"{node}: {exc}") from None
            if not accepted:
                raise ActivationError(f"{node}: {'configure' if state == 'unconfigured' else 'activate'} refused "
                                      "(its log says why)")


def reactivate(call: Call, node: str, timeout: float = 5.0) -> None:
    """After a fault or an Estop deactivated ``node``: wait for it to be inactive, then activate it."""
    deadline = time.monotonic() + timeout
    while _state_or_error(call, node) == "active":
        if time.monotonic() > deadline:
            raise ActivationError(f"{node}: still active after {timeout} s (no fault to recover from?)")
        time.sleep(POLL)
    activate_in_order(call, [node], timeout)


def _state_or_error(call: Call, node: str) -> str:
    try:
        return lifecycle_state(call, node)
    except TimeoutError as exc:
        raise ActivationError(f"{node}: {exc}") from None


class ServiceClients:
    """One client per service of ``node``, made on first use and kept: a client made per call is new endpoints
    that a running stack must discover each time, and that discovery holds it up (docs/safety.md), so polling
    a lifecycle state must not make one per poll."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._clients: dict[tuple[type, str], Any] = {}

    def get(self, srv_type: type, name: str) -> Any:
        key = (srv_type, name)
        client = self._clients.get(key)
        if client is None:
            client = self._clients[key] = self._node.create_client(srv_type, name)
        return client


class ServiceCaller:
    """A node of its own (own context, the environment's domain) for ``Call``s from a plain process."""

    def __init__(self, args: Sequence[str] | None = None, name: str = "activate") -> None:
        self._context = rclpy.Context()
        # No rclpy signal handlers: the process's own say what a signal does (``launcher.run_until_signal`` stops
        # its children in order); rclpy's would shut this context down under a call in progress.
        rclpy.init(args=list(args) if args is not None else [name], context=self._context,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node(name, context=self._context)
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._clients = ServiceClients(self.node)

    def call(self, srv_type: type, name: str, request: Any, timeout: float) -> Any:
        """``request`` to service ``name`` (its client kept until ``close``): the answer, or TimeoutError."""
        client = self._clients.get(srv_type, name)
        if not client.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service {name} not available")
        future = client.call_async(request)
        self._executor.spin_until_future_complete(future, timeout_sec=timeout)
        if not future.done():
            raise TimeoutError(f"service {name} did not answer")
        return future.result()

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        self._context.try_shutdown()

    def __enter__(self) -> ServiceCaller:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

