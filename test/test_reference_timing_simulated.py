"""How the controller uses a reference's instants, in simulated time (``sim.supervised_loop``): the deployed
stack and supervisor against the fake's drives, fed a move of shoulder_lift (0.3 rad against gravity in 1.5 s)
the way the planner's messages would bring it. Each case is judged against the same move fed every period
for the instant it is sent (the reference), not against figures of the code under test. Before, these ran on
an in-process graph on the wall clock (test_faults), comparing two live runs.
"""
from __future__ import annotations

import numpy as np
from conftest import smooth_move

from mobmanip_ros.control.supervisor import ACTIVE, TimedReference
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.ros.controller_parameters import SPECS as CONTROLLER_SPECS
from mobmanip_ros.ros.graph import deployed_parameters
from mobmanip_ros.sim.supervised_loop import SupervisedRobot

SHOULDER_LIFT = 5
MOVE = 1.5
"""s: the move's length."""


def run_move(robot_config, robot_layout, every: int = 1, lead: float = 0.0, instant_shift: float | None = None,
             held: bool = False) -> dict[str, np.ndarray]:
    """Armed on a still reference, then the move; a reference every ``every`` periods, each for ``lead`` s after
    it is sent (time_from_start) and marked for that instant (or, with ``instant_shift``, wrongly for
    ``instant_shift`` s after it is sent). ``held``: between two of them, the last one again every period, marked
    for now (a zero-order hold, what a law that ignored the instants would track). Per period from the move's
    start: time, the joint's position and its target, the torque the drives applied."""
    rig = SupervisedRobot(robot_config, robot_layout, deployed_parameters("hybrid_controller", CONTROLLER_SPECS))
    start = np.concatenate([np.zeros(4), rig.fake.plant.state.q])
    delta = np.zeros(10)
    delta[SHOULDER_LIFT] = 0.3
    profile, move_start = smooth_move(start, delta, MOVE), None
    rows: list[tuple[float, float, float, float]] = []
    modes: set[str] = set()
    k = 0
    while move_start is None or rig.t < move_start + MOVE + 0.3:
        torque = rig.advance()
        if move_start is None and rig.supervisor.mode == ACTIVE:
            move_start = rig.t
        if k % every == 0:
            since = 0.0 if move_start is None else rig.t - move_start
            shift = lead if instant_shift is None else instant_shift
            sent = ActuatorReference(*profile(since + lead))
            rig.supervisor.set_reference(TimedReference(sent, rig.t, rig.t, rig.t + shift))
        elif held:
            rig.supervisor.set_reference(TimedReference(sent, rig.t, rig.t, rig.t))
        rig.deliver()
        k += 1
        if move_start is not None:
            modes.add(rig.supervisor.mode)
            rows.append((rig.t - move_start, rig.fake.plant.state.q[SHOULDER_LIFT - 4],
                         profile(rig.t - move_start)[0][SHOULDER_LIFT], torque[SHOULDER_LIFT]))
        assert rig.t < 5.0 + MOVE, rig.logs
    assert modes == {ACTIVE}, rig.logs
    t, q, target, torque = np.array(rows).T
    return {"t": t, "q": q, "target": target, "torque": torque}


def torque_variation(run: dict) -> float:
    """N m: the total variation of the joint's applied torque over the move (its smoothness)."""
    inside = (run["t"] > 0.2) & (run["t"] < MOVE - 0.2)
    return float(np.abs(np.diff(run["torque"][inside])).sum())


def tracking_error(run: dict) -> float:
    """rad: the joint's largest distance from the move at the same instant, after the first 0.3 s."""
    inside = (run["t"] > 0.3) & (run["t"] < MOVE - 0.3)
    return float(np.abs(run["q"][inside] - run["target"][inside]).max())


def test_a_sparse_reference_is_brought_to_each_sample_instead_of_stepping(robot_config, robot_layout) -> None:
    """A reference every tenth period (25 Hz, as from a planner late now and then) is brought to each sample's
    instant by its velocity and acceleration. Its torque varies far less than the same references held until
    the next one (the steps a law blind to the instants would track), and tracks as closely as one every
    period. (The rest of the variation is the second-order hold's: over 40 ms the move's jerk changes its
    acceleration by 0.055 rad/s^2, a step of about 0.9 N m at each new reference.)"""
    every_period = run_move(robot_config, robot_layout)
    sparse = run_move(robot_config, robot_layout, every=10)
    steps = run_move(robot_config, robot_layout, every=10, held=True)
    assert torque_variation(sparse) < 0.25 * torque_variation(steps), (torque_variation(sparse),
                                                                      torque_variation(steps))
    assert tracking_error(sparse) < 1.5 * tracking_error(every_period) + 1e-5


def test_a_reference_is_tracked_at_the_instant_its_time_from_start_names(robot_config, robot_layout) -> None:
    """A point sent 40 ms ahead, marked for that instant, moves the joint as the same move sent for now does;
    the same point taken as if for now runs the joint ahead (the failure this guards against)."""
    on_time = tracking_error(run_move(robot_config, robot_layout))
    ahead = tracking_error(run_move(robot_config, robot_layout, lead=0.04))
    misread = tracking_error(run_move(robot_config, robot_layout, lead=0.04, instant_shift=0.0))
    assert ahead < 1.5 * on_time + 1e-4, (ahead, on_time)
    assert misread > 3.0 * ahead and misread > 2e-3, (misread, ahead)
