"""Particle swarm optimisation (the paper's §5 gain tuning), minimising over a box.

The global-best swarm of Kennedy and Eberhart with Clerc and Kennedy's constriction coefficients
(w = 0.7298, c1 = c2 = 1.49618; IEEE Trans. Evol. Comput. 6(1), 2002), velocities clamped to a
fraction of the box, positions clipped to it (a particle that hits a wall stops in that
coordinate). The start point, if given, is one of the initial particles, so the result is never
worse than it on the objective. The objective takes a batch of points and returns their values,
so the caller can evaluate a generation in parallel.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class PsoOptions:
    particles: int = 8
    iterations: int = 6
    inertia: float = 0.7298
    cognitive: float = 1.49618
    social: float = 1.49618
    max_velocity: float = 0.25       # fraction of the box per iteration
    seed: int = 0

    def __post_init__(self) -> None:
        if self.particles < 2 or self.iterations < 1:
            raise ValueError(f"need at least 2 particles and 1 iteration, got {self}")


@dataclass
class PsoResult:
    best_position: NDArray[np.float64]
    best_value: float
    start_value: float | None                      # the start point's value, if one was given
    history: list[float] = field(default_factory=list)   # best value after each generation (0: initial)
    evaluations: int = 0


def minimise(objective: Callable[..., NDArray[np.float64]], lower: NDArray, upper: NDArray,
             options: PsoOptions = PsoOptions(), start: NDArray | None = None,
             progress: Callable[[int, float], None] | None = None, bounded: bool = False) -> PsoResult:
    """Minimise ``objective`` (batch of points (k, d) -> values (k,)) over the box [lower, upper];
    ``progress(generation, best)`` after each generation. ``bounded``: the objective is called as
    ``objective(points, bounds)`` with each particle's best value so far (inf at first), and where a point's
    value exceeds its bound any value above the bound will do: the swarm only compares it with that bound,
    so an objective that stops such a point early (at a lower bound of its value) changes nothing."""
    lower, upper = np.asarray(lower, float), np.asarray(upper, float)
    if lower.shape != upper.shape or np.any(upper <= lower):
        raise ValueError(f"need lower < upper per coordinate, got {lower} and {upper}")
    rng = np.random.default_rng(options.seed)
    span = upper - lower
    x = lower + rng.random((options.particles, lower.size)) * span
    if start is not None:
        x[0] = np.clip(np.asarray(start, float), lower, upper)
    v = (rng.random(x.shape) - 0.5) * options.max_velocity * span
    values = _checked(objective(x, np.full(options.particles, np.inf)) if bounded else objective(x),
                      options.particles)
    best_x, best_f = x.copy(), values.copy()
    g = int(np.argmin(best_f))
    result = PsoResult(best_x[g].copy(), float(best_f[g]), float(values[0]) if start is not None else None,
                       [float(best_f[g])], options.particles)
    if progress:
        progress(0, result.best_value)
    for generation in range(1, options.iterations + 1):
        r1, r2 = rng.random(x.shape), rng.random(x.shape)
        v = (options.inertia * v + options.cognitive * r1 * (best_x - x)
             + options.social * r2 * (result.best_position - x))
        v = np.clip(v, -options.max_velocity * span, options.max_velocity * span)
        x = x + v
        hit = (x < lower) | (x > upper)
        x, v = np.clip(x, lower, upper), np.where(hit, 0.0, v)
        values = _checked(objective(x, best_f.copy()) if bounded else objective(x), options.particles)
        result.evaluations += options.particles
        better = values < best_f
        best_x[better], best_f[better] = x[better], values[better]
        g = int(np.argmin(best_f))
        if best_f[g] < result.best_value:
            result.best_position, result.best_value = best_x[g].copy(), float(best_f[g])
        result.history.append(result.best_value)
        if progress:
            progress(generation, result.best_value)
    return result


def _checked(values: NDArray, n: int) -> NDArray[np.float64]:
    values = np.asarray(values, float)
    if values.shape != (n,):
        raise ValueError(f"objective returned shape {values.shape}, expected ({n},)")
    return np.where(np.isfinite(values), values, np.inf)
