"""ros/rclpy_internals.py's four uses of rclpy internals: each check fails, naming the use, when an rclpy
release renames or removes what it relies on; and the guarded transition does what it is for."""
from __future__ import annotations

import inspect

import pytest
from rclpy.lifecycle.node import LifecycleNodeMixin

from mobmanip_ros.ros import rclpy_internals
from mobmanip_ros.ros.managed import ManagedNode


def test_the_extensions_exceptions_are_still_there() -> None:
    assert issubclass(rclpy_internals.RCLError, Exception), "rclpy_implementation.RCLError changed"
    assert issubclass(rclpy_internals.UnknownROSArgsError, Exception), "rclpy_implementation.UnknownROSArgsError"


def test_the_state_machine_is_still_where_the_label_is_read() -> None:
    source = inspect.getsource(LifecycleNodeMixin.__init__)
    assert "self._state_machine = " in source, "LifecycleNodeMixin no longer keeps _state_machine"
    assert "current_state" in inspect.getsource(LifecycleNodeMixin), "its current_state is no longer read so"


def test_every_transition_still_goes_through_the_guarded_method() -> None:
    """The service's callback and the trigger_* methods call ``__change_state``: if rclpy renamed it, the
    guard would silently never run."""
    assert callable(getattr(LifecycleNodeMixin, rclpy_internals.CHANGE_STATE, None)), "__change_state is gone"
    for name in ("trigger_configure", "trigger_deactivate"):
        assert "self.__change_state(" in inspect.getsource(getattr(LifecycleNodeMixin, name)), name
    callback = [m for n, m in inspect.getmembers(LifecycleNodeMixin) if n.endswith("__on_change_state")]
    assert callback and "self.__change_state(" in inspect.getsource(callback[0]), "the service callback changed"
    assert getattr(ManagedNode, rclpy_internals.CHANGE_STATE) is not getattr(LifecycleNodeMixin,
                                                                              rclpy_internals.CHANGE_STATE)


def test_a_nodes_overrides_are_still_read_where_rclpy_keeps_them(ros_domain: int) -> None:
    """A command-line override that no declaration takes: rclpy still holds it, under its name, as a Parameter
    (a node is built without an executor or a graph: nothing is spun)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.parameter import Parameter

    context = Context()
    rclpy.init(args=["--ros-args", "-p", "old_name:=2.5", "-p", "declared:=1"], context=context,
               domain_id=ros_domain)
    try:
        node = Node("overrides_probe", context=context)
        node.declare_parameter("declared", 0)
        overrides = rclpy_internals.parameter_overrides(node)
        assert isinstance(overrides["old_name"], Parameter) and overrides["old_name"].value == 2.5
        assert overrides["declared"].value == 1 and node.get_parameter("declared").value == 1
        assert "old_name" not in [p.name for p in node.get_parameters_by_prefix("").values()]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.live
def test_a_transition_the_state_has_not_is_refused_and_the_node_lives_on() -> None:
    # ros2/rclpy#1209: from inactive or active, configure is no transition of the state machine; unguarded,
    # rclpy raises RCLError out of the change_state service's callback and the executor ends.
    from mobmanip_ros.nodes.fake_hardware import FakeHardware
    from mobmanip_ros.ros.graph import RosGraph

    with RosGraph([FakeHardware]) as g:
        node = g.nodes["fake_hardware"]
        before = node.lifecycle_state
        assert node.trigger_configure() == rclpy_internals.TransitionCallbackReturn.FAILURE
        assert node.lifecycle_state == before
