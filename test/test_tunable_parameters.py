"""Gains change at run time through the parameter services, as `ros2 param set` does it (issue 12, item 7):
rclpy's own parameter client against the running controller. Accepted values reach the law in place;
out-of-range, inconsistent, chattering or start-only values are refused with the reason."""
from __future__ import annotations

import time

import numpy as np
import pytest
from harness import ReferenceFeed
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from test_faults import controller_graph, start_position, still

pytestmark = pytest.mark.live


def set_parameters(g, values: dict) -> list:
    client = AsyncParameterClient(g.probe, "hybrid_controller")
    assert client.wait_for_services(5.0)
    future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
    deadline = time.monotonic() + 5.0
    while not future.done():
        assert time.monotonic() < deadline, "no reply from the parameter service"
        time.sleep(0.01)
    return future.result().results


@pytest.fixture
def tracking():
    with controller_graph() as g:
        fake, controller = g.nodes["fake_hardware"], g.nodes["hybrid_controller"]
        feed = ReferenceFeed(g, controller.names, still(start_position(fake)))
        feed.play()
        try:
            g.wait_for(lambda: controller.mode == "active", 5.0, "active")
            yield g, controller
        finally:
            feed.close()


def test_accepted_gains_reach_the_running_law(tracking) -> None:
    g, controller = tracking
    [k0, kp] = set_parameters(g, {"smc.k0": 12.0, "smc.kp": 14.0})
    assert k0.successful and kp.successful
    assert (controller.loop.stack.controller.gains.k0, controller.loop.stack.controller.gains.kp) == (12.0, 14.0)
    assert controller.get_parameter("smc.k0").value == 12.0
    hold = [0.0] * 4 + [700.0, 700.0, 450.0, 90.0, 90.0, 50.0]
    assert set_parameters(g, {"hold.kp": hold})[0].successful
    assert list(controller.loop.stack.hold_kp) == hold
    time.sleep(0.5)
    assert controller.mode == "active", controller.reason


@pytest.mark.parametrize("values, reason", [
    ({"smc.k0": -1.0}, ""),                                    # rclpy's range check (the descriptor's)
    ({"smc.gamma": 1.0}, "gamma"),                             # below the row's range (gamma > 1)
    ({"smc.boundary_layer": 0.001}, "chatter"),                # in range, but too thin for the period
    ({"hold.kp": [1.0, 2.0]}, "a list of 10"),                 # wrong length
    ({"law": "pid"}, ""),                                      # start-only: read-only
    # Issue 20: accepted before, each kicked the arm or made the hold unstable at 250 Hz.
    ({"smc.integral_gain": 1e5}, "ring"),                     # over 4 (K0/Phi + kp)^2 (sim.yaml: 3600)
    ({"hold.kp": [0.0] * 4 + [1e5] * 6}, "effort limit"),      # 1e5 N m/rad: 1000 N m at 10 mrad
    ({"use_sim_time": True}, "not this node's"),               # would switch the clock every age is judged by
])
def test_refused_changes_say_why_and_leave_the_law_as_it_was(tracking, values, reason) -> None:
    g, controller = tracking
    gains = controller.loop.stack.controller.gains
    [result] = set_parameters(g, values)
    assert not result.successful
    assert reason in result.reason and result.reason, result.reason
    assert controller.loop.stack.controller.gains == gains
    [name] = values
    assert controller.get_parameter(name).value != values[name]


def test_the_packages_params_file_sets_the_grouped_names_as_rclpy_reads_it(ros_domain) -> None:
    """config/hybrid_controller.yaml nests the gains (``smc: {alpha: ...}``): rclpy's own params-file parser
    gives the node the same dotted names and values as the harness's reader (``params_from_file``)."""
    import rclpy

    from mobmanip_ros.nodes.hybrid_controller import HybridControllerNode
    from mobmanip_ros.resources import config_file
    from mobmanip_ros.ros.graph import params_from_file

    path = str(config_file("hybrid_controller.yaml"))
    context = rclpy.Context()
    rclpy.init(args=["test", "--ros-args", "--params-file", path], context=context, domain_id=ros_domain)
    try:
        node = HybridControllerNode(context=context)
        _, per_node = params_from_file(path)
        expected = per_node["hybrid_controller"]
        assert expected["smc.alpha"] == 20.0 and expected["law"] == "hybrid"
        for name, value in expected.items():
            assert node.get_parameter(name).value == value, name
        node.destroy_node()
    finally:
        context.try_shutdown()


def test_the_surface_integral_retunes_bumplessly_and_is_not_dropped_while_it_holds_the_payload(tracking) -> None:
    g, controller = tracking
    law = controller.loop.stack.controller

    def held() -> np.ndarray:
        with controller.loop.lock:  # between two control cycles
            return law.gains.integral_gain * law.integral.sigma

    time.sleep(2.0)                                           # the fake's payload: the integral has taken it up
    before = held()
    assert abs(before).max() > 0.1, before
    [dropped] = set_parameters(g, {"smc.integral_gain": 0.0})
    assert not dropped.successful and "would drop" in dropped.reason, dropped.reason
    [changed] = set_parameters(g, {"smc.integral_gain": 2 * law.gains.integral_gain})
    assert changed.successful, changed.reason
    # Rescaled, it holds the same acceleration (unscaled it would double); the rest is its slow drift.
    np.testing.assert_allclose(held(), before, rtol=0.1, atol=0.05)
    time.sleep(0.5)
    assert controller.mode == "active", controller.reason
