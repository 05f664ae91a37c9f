"""PSO: finds known minima, respects the box, never ends worse than its start point, is repeatable."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.tuning.pso import PsoOptions, minimise


def sphere(x):
    return np.sum((x - 0.3) ** 2, axis=1)


def rosenbrock(x):
    return np.sum(100.0 * (x[:, 1:] - x[:, :-1] ** 2) ** 2 + (1.0 - x[:, :-1]) ** 2, axis=1)


def test_finds_the_minimum_of_a_sphere_and_of_rosenbrock() -> None:
    r = minimise(sphere, -np.ones(4), np.ones(4), PsoOptions(particles=20, iterations=60))
    np.testing.assert_allclose(r.best_position, 0.3, atol=1e-3)
    r = minimise(rosenbrock, np.full(2, -2.0), np.full(2, 2.0), PsoOptions(particles=30, iterations=150, seed=2))
    np.testing.assert_allclose(r.best_position, 1.0, atol=0.05)
    assert r.best_value < 1e-3


def test_stays_in_the_box_and_history_never_increases() -> None:
    seen = []

    def objective(x):
        seen.append(x.copy())
        return np.sum(x, axis=1)           # minimum at the lower corner
    r = minimise(objective, np.array([1.0, -2.0]), np.array([3.0, 5.0]), PsoOptions(particles=6, iterations=15))
    points = np.vstack(seen)
    assert np.all(points >= [1.0, -2.0]) and np.all(points <= [3.0, 5.0])
    assert np.all(np.diff(r.history) <= 0)
    np.testing.assert_allclose(r.best_position, [1.0, -2.0], atol=0.05)
    assert r.evaluations == 6 * 16


def test_start_point_is_evaluated_and_never_beaten_downwards() -> None:
    start = np.array([0.3, 0.3])          # the optimum itself
    r = minimise(sphere, -np.ones(2), np.ones(2), PsoOptions(particles=4, iterations=2), start=start)
    assert r.start_value == pytest.approx(0.0) and r.best_value <= r.start_value


def test_same_seed_same_result_and_nan_is_treated_as_worst() -> None:
    def noisy(x):
        values = sphere(x)
        values[x[:, 0] > 0.8] = np.nan   # "the simulation blew up"
        return values
    a = minimise(noisy, -np.ones(3), np.ones(3), PsoOptions(seed=5))
    b = minimise(noisy, -np.ones(3), np.ones(3), PsoOptions(seed=5))
    np.testing.assert_array_equal(a.best_position, b.best_position)
    assert np.isfinite(a.best_value)
    with pytest.raises(ValueError):
        minimise(sphere, np.ones(2), np.zeros(2))
