"""Managed (lifecycle) nodes: every node that touches the drives' buses, as ros2_control and ros_odrive do it.

``ManagedNode`` is an ``rclpy.lifecycle.LifecycleNode`` whose subclasses write four plain methods:
``configure`` (open the bus, check its load), ``activate`` (may move motors), ``deactivate`` (idle/brake) and
``cleanup`` (close the bus). Each transition's failure is one logged line, kept in ``transition_error``, and
the transition's result is FAILURE (back where it was) instead of rclpy's silent ERROR; shutdown from any
state runs deactivate and cleanup as they apply, so ``destroy_node`` always leaves the drives safe.

``initial_state`` is where a node goes at start (``bring_up``, by the executable and the test harness):
``inactive`` by default (configured, buses open, drives idle: a restarted controller never arms itself),
``unconfigured``, or ``active``; a failed start-up transition ends the executable with one ``error:`` line
and exit code 2. ``lifecycle_state`` names the node's state ("unconfigured", "inactive", "active", ...).
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import can
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.node import Node

from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.ros.parameters import ParameterSpec, declare
from mobmanip_ros.ros.rclpy_internals import lifecycle_state_label, refuse_invalid_transitions

UNCONFIGURED, INACTIVE, ACTIVE = "unconfigured", "inactive", "active"
INITIAL_STATES = (UNCONFIGURED, INACTIVE, ACTIVE)
INITIAL_STATE_SPEC = ParameterSpec("initial_state", INACTIVE, "lifecycle state taken at start: unconfigured, "
                                   "inactive (buses open, drives idle) or active (the drives may be armed)")
TRANSITION_ERRORS = (ValueError, OSError, can.CanError)
"""What a transition's own work raises on bad input (a config, a CAN interface that is down): a FAILURE with
its reason. Anything else is a bug: rclpy's ERROR path (on_error, then unconfigured)."""
SUCCESS, FAILURE = TransitionCallbackReturn.SUCCESS, TransitionCallbackReturn.FAILURE


@refuse_invalid_transitions          # a transition the state has not: refused and logged (ros2/rclpy#1209)
class ManagedNode(LifecycleNode):
    """A lifecycle node with one failure line per refused transition (see the module's docstring)."""

    def __init__(self, name: str, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.transition_error = ""
        self.initial_state = declare(self, [INITIAL_STATE_SPEC])[INITIAL_STATE_SPEC.name]
        if self.initial_state not in INITIAL_STATES:
            raise ConfigError(f"{name}: initial_state must be one of {', '.join(INITIAL_STATES)}, "
                              f"got {self.initial_state!r}")

    @property
    def lifecycle_state(self) -> str:
        return lifecycle_state_label(self)

    @property
    def is_active(self) -> bool:
        return self.lifecycle_state == ACTIVE

    def configure(self) -> None:
        """unconfigured -> inactive: open the buses; no motor moves."""

    def activate(self) -> None:
        """inactive -> active."""

    def deactivate(self) -> None:
        """active -> inactive: every drive idle or braked before this returns."""

    def cleanup(self) -> None:
        """inactive -> unconfigured: close the buses."""

    def _run(self, what: str, work: Callable[[], None], then: Callable[[], TransitionCallbackReturn]
             ) -> TransitionCallbackReturn:
        try:
            work()
        except TRANSITION_ERRORS as exc:
            self.transition_error = f"{self.get_name()}: {what} failed: {' '.join(str(exc).split())}"
            self.get_logger().error(self.transition_error)
            return FAILURE
        self.transition_error = ""
        self.get_logger().info(f"{what}: done")
        return then()

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("configure", self.configure, lambda: super(ManagedNode, self).on_configure(state))

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("activate", self.activate, lambda: super(ManagedNode, self).on_activate(state))

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("deactivate", self.deactivate, lambda: super(ManagedNode, self).on_deactivate(state))

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        return self._run("cleanup", self.cleanup, lambda: super(ManagedNode, self).on_cleanup(state))

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """From any primary state: deactivate and clean up as they apply (``state`` is the one it left); a
        step that fails is logged and the next one still runs."""
        if state.label == ACTIVE:
            self._best_effort("deactivate", self.deactivate)
            super().on_deactivate(state)
        if state.label in (ACTIVE, INACTIVE):
            self._best_effort("cleanup", self.cleanup)
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """A transition raised something unexpected: make the drives safe and close what is open (a configure
        that raised part-way may have opened buses), then unconfigured."""
        self.get_logger().error(f"transition from {state.label} raised; cleaning up to unconfigured")
        self._best_effort("deactivate", self.deactivate)
        self._best_effort("cleanup", self.cleanup)
        return SUCCESS

    def _best_effort(self, what: str, step: Callable[[], None]) -> None:
        try:
            step()
        except Exception as exc:  # noqa: BLE001 - the steps after it must still run
            self.get_logger().error(f"{what} failed: {exc!r}")

    def release(self) -> None:
        """After the shutdown transitions, before the node's endpoints are destroyed (a child process's end)."""

    def destroy_node(self) -> None:
        if self.lifecycle_state in (UNCONFIGURED, INACTIVE, ACTIVE):
            self.trigger_shutdown()
        self.release()
        super().destroy_node()


def bring_up(nodes: Sequence[Node]) -> str | None:
    """Take every managed node in ``nodes`` to its ``initial_state``: all configured first, then activated in
    ``nodes``' order (the drives before what commands them). The first failure's line, or None."""
    managed = [n for n in nodes if isinstance(n, ManagedNode)]
    for targets, step in (((INACTIVE, ACTIVE), "trigger_configure"), ((ACTIVE,), "trigger_activate")):
        for node in managed:
            if node.initial_state in targets and getattr(node, step)() != SUCCESS:
                return node.transition_error or f"{node.get_name()}: {step.removeprefix('trigger_')} failed"
    return None
