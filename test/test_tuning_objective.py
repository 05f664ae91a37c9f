"""The tuning objective's early stop: a lower bound of J that only grows, and a swarm that takes the same path
with it as with every run to its end."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.experiments.configuration import deployed_planner
from mobmanip_ros.experiments.runner import Workers, simulate
from mobmanip_ros.experiments.scenarios import Case, Variant
from mobmanip_ros.tuning.objective import (
    PID_SPACE,
    PartialScore,
    Weights,
    evaluate,
    score,
    start_point,
    trajectory_set,
)
from mobmanip_ros.tuning.pso import PsoOptions, minimise


def test_the_partial_score_bounds_the_runs_j_from_below_and_grows_to_it(robot_config) -> None:
    """Against ``score`` of the finished run's metrics (``experiments/metrics.py``), an independent sum."""
    weights = Weights()
    trajectory = trajectory_set(3, 1, 3.0)[0]
    partial, bounds = PartialScore(trajectory.duration, weights), []
    run = simulate(Case(trajectory, Variant("smc", "smc"), trajectory.duration, 1, ControllerSettings("smc"),
                        deployed_planner()),
                   robot_config, watch=lambda log: bounds.append(partial.update(log)))
    final = score(run.metrics, trajectory.duration, weights)
    assert len(bounds) == 3 and np.all(np.diff(bounds) > 0), bounds
    assert bounds[-1] <= final
    assert bounds[-1] == pytest.approx(final, rel=0.01)     # only the last row's work is not counted yet


def test_a_bounded_swarm_takes_the_same_path_as_one_that_runs_every_candidate_to_its_end(robot_config) -> None:
    trajectories = trajectory_set(5, 2, 1.5)
    options = PsoOptions(particles=4, iterations=2, seed=3)
    cut = []
    with Workers(4) as workers:
        def full(points):
            return evaluate("pid", points, trajectories, robot_config, Weights(), 1, workers).values

        def bounded(points, bounds):
            evaluation = evaluate("pid", points, trajectories, robot_config, Weights(), 1, workers, bounds=bounds)
            cut.extend(evaluation.cut.tolist())
            assert np.all(evaluation.values[evaluation.cut] > bounds[evaluation.cut])
            return evaluation.values

        box = (np.array(PID_SPACE.lower), np.array(PID_SPACE.upper))
        a = minimise(full, *box, options, start=start_point("pid"))
        b = minimise(bounded, *box, options, start=start_point("pid"), bounded=True)
    assert any(cut), "no candidate was stopped: the test would not tell"
    np.testing.assert_array_equal(a.best_position, b.best_position)
    assert a.history == b.history and a.best_value == b.best_value
