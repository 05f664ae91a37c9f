"""Every use this package makes of rclpy internals, each in one place (issue 23 item 3);
test/test_rclpy_internals.py fails loudly, naming which, when an rclpy release changes one.

1. ``RCLError`` and ``UnknownROSArgsError``: what ``rclpy.init`` raises for bad ``--ros-args`` and an rcl
   call for a refused name or file. rclpy exports them only from its C extension (``rclpy_implementation``);
   an executable turns them into one ``error:`` line and exit code 2 (``spin.startup_error``).
2. A lifecycle node's current state: rclpy's ``LifecycleNodeMixin`` keeps its state machine private
   (``_state_machine``) and has no public getter in Jazzy (the ``~/get_state`` service is the public way:
   a service call on oneself, from inside one's own callbacks).
3. A transition the current state does not have (``ros2 lifecycle set`` of deactivate on an inactive node):
   rclpy's ``__change_state`` raises ``RCLError`` out of the change_state service's callback, which ends the
   executor and the process with it. That is ros2/rclpy#1209 (https://github.com/ros2/rclpy/issues/1209),
   fixed upstream by ros2/rclpy#1319; the Jazzy wheels here do not have the fix.
   ``refuse_invalid_transitions`` wraps the name-mangled method so the transition is refused with a logged
   reason; with the fix in rclpy it is never reached and changes nothing.
4. A node's parameter overrides (command line, params files) before they are declared: rclpy keeps them in
   ``Node._parameter_overrides`` with no public getter, and silently ignores an override that no declaration
   takes. Read to name a value rclpy refused (``parameters.declare``'s error) and to refuse a renamed
   parameter's old name instead of ignoring it (``hybrid_controller``).
"""
from __future__ import annotations

from collections.abc import Mapping

from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.lifecycle.node import LifecycleNodeMixin
from rclpy.node import Node
from rclpy.parameter import Parameter

RCLError = _rclpy.RCLError
UnknownROSArgsError = _rclpy.UnknownROSArgsError
CHANGE_STATE = "_LifecycleNodeMixin__change_state"
"""``LifecycleNodeMixin.__change_state`` as Python mangles it: every transition, by service or trigger_*."""


def parameter_overrides(node: Node) -> Mapping[str, Parameter]:
    """name -> the override rclpy holds for ``node`` (command line, then params files), declared or not."""
    return node._parameter_overrides


def lifecycle_state_label(node: LifecycleNodeMixin) -> str:
    """"unconfigured", "inactive", "active", "finalized" or a transition state's label."""
    return node._state_machine.current_state[1]


def refuse_invalid_transitions(cls: type) -> type:
    """``cls`` (a LifecycleNode subclass) with rclpy's transition step guarded: an ``RCLError`` from it (a
    transition the state machine does not have) is a logged warning and a FAILURE, not an exception out of a
    service callback."""
    original = getattr(LifecycleNodeMixin, CHANGE_STATE)

    def change_state(self, transition_id: int) -> TransitionCallbackReturn:
        try:
            return original(self, transition_id)
        except RCLError as exc:
            self.get_logger().warning(f"transition {transition_id} refused in state {lifecycle_state_label(self)}: "
                                      f"{' '.join(str(exc).split())}")
            return TransitionCallbackReturn.FAILURE
    setattr(cls, CHANGE_STATE, change_state)
    return cls
