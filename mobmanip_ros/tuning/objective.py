"""What ``tune`` optimises: the search space per control law and this project's objective J (tracking error,
energy and chattering), evaluated on the offline loop over a set of trajectories.

Objective per trajectory (the paper names only "energy consumption and tracking error", with no formula or
weights; the chattering term and the weights are this project's): J = RMS TCP error (mm) + ``energy`` x mean
mechanical power (W) + ``chattering`` x the chattering index (the arm torque's total variation per second,
N m/s, ``experiments/metrics.py``), averaged over the set;
a run that diverges (TCP error over ``DIVERGED`` m, or a non-finite state) scores ``PENALTY``. Search spaces:

* hybrid and smc: the sliding surface's alpha, beta, gamma, rho (Eq. 43), the reaching law's K0 and k_p
  (Eq. 44), and what shapes its chattering: the boundary layer Phi, the epsilon-region where phi turns
  linear (its stiffness there is beta epsilon^(rho-1)), the error-rate filter and the surface integral's
  gain (``core/sliding_mode.py``'s extensions; both 0 in the start point, the paper's law); the boundary
  layer is raised to the sampling bound ``minimum_boundary_layer`` when a candidate needs it (otherwise the
  sampled law chatters by construction);
* pid: one factor each on the default K_p, K_i and K_d of every actuator, and the K_d term's low-pass (the
  baseline's fair tuning: the same objective, budget and trajectories as the sliding-mode laws; with
  ``pid.feedforward`` in the base settings, the PID + feed-forward row).

Trajectories are drawn from the experiments' kinds (stadium with turns, vertical TCP circle) with
parameters drawn from a seed, so training and held-out sets differ.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.controller_settings import ControllerSettings, PidGains
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.core.sliding_mode import SlidingModeGains, minimum_boundary_layer
from mobmanip_ros.experiments.cluster import ClusterWorkers
from mobmanip_ros.experiments.configuration import deployed_planner
from mobmanip_ros.experiments.metrics import N_WHEELS
from mobmanip_ros.experiments.runner import Workers, simulate
from mobmanip_ros.experiments.scenarios import (
    CONTROL_RATE,
    Case,
    Scenario,
    StadiumRun,
    Variant,
    VerticalCircleRun,
)
from mobmanip_ros.sim.closed_loop import LoopLog

DIVERGED = 1.0          # m of TCP error
PENALTY = 1e6


@dataclass(frozen=True)
class SearchSpace:
    names: tuple[str, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]


SLIDING_SPACE = SearchSpace(("alpha", "beta", "gamma", "rho", "k0", "kp", "boundary_layer", "epsilon",
                             "error_rate_filter", "integral_gain"),
                            (2.0, 2.0, 1.1, 0.55, 0.0, 5.0, 0.2, 1e-4, 0.0, 0.0),
                            (200.0, 60.0, 2.5, 0.95, 80.0, 80.0, 40.0, 0.2, 0.05, 5000.0))
"""Widened where the tuned optima sat on the edge (issue 21 item 6): alpha 60 -> 200, Phi 10 -> 40 rad/s,
epsilon 0.05 -> 0.2 rad, k_I 1 000 -> 5 000 1/s^2 (the PSO at the paper's scale has not been run in them yet)."""
PID_SPACE = SearchSpace(("kp_scale", "ki_scale", "kd_scale", "derivative_filter"), (0.2, 0.2, 0.2, 0.0),
                        (100.0, 100.0, 20.0, 0.05))
"""K_p and K_i widened from 20x (where the tuned PID sat) to 100x; the K_d term's low-pass (s), as the sliding-mode
laws have their error-rate filter."""
SPACES = {"hybrid": SLIDING_SPACE, "smc": SLIDING_SPACE, "pid": PID_SPACE}


def start_point(mode: str) -> NDArray[np.float64]:
    """The package defaults (the paper's §5 gains; the default PID) in the search space's coordinates."""
    if mode == "pid":
        return np.array([1.0, 1.0, 1.0, PidGains().derivative_filter])
    g = SlidingModeGains()
    return np.array([getattr(g, n) for n in SLIDING_SPACE.names])


def settings_at(mode: str, x: NDArray, base: ControllerSettings | None = None) -> ControllerSettings:
    """The controller settings at point ``x`` of ``mode``'s search space."""
    base = base or ControllerSettings(mode)
    if mode == "pid":
        kp, ki, kd, derivative_filter = (float(v) for v in x)
        return replace(base, mode=mode, pid=replace(PidGains().scaled(kp, ki, kd), derivative_filter=derivative_filter))
    gains = replace(base.sliding, **{n: float(v) for n, v in zip(SLIDING_SPACE.names, x, strict=True)})
    layer = max(gains.boundary_layer, minimum_boundary_layer(gains, 1.0 / CONTROL_RATE))
    return replace(base, mode=mode, sliding=replace(gains, boundary_layer=layer))


def trajectory_set(seed: int, count: int, duration: float) -> list[Scenario]:
    """``count`` trajectories of alternating kinds with parameters drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        if k % 2 == 0:
            run = StadiumRun(float(rng.uniform(0.5, 2.0)), float(rng.uniform(0.4, 1.0)), float(rng.uniform(0.12, 0.22)))
        else:
            run = VerticalCircleRun(float(rng.uniform(0.05, 0.12)), float(rng.uniform(6.0, 12.0)),
                                    float(rng.uniform(0.0, 0.05)))
        out.append(Scenario(f"tune_{seed}_{k}", run.describe(), duration, run, ()))
    return out


@dataclass(frozen=True)
class Weights:
    energy: float = 0.05        # mm of RMS TCP error one watt of mean mechanical power is worth
    chattering: float = 0.005   # mm of RMS TCP error one N m/s of the chattering index is worth


def score(metrics: dict[str, float], duration: float, weights: Weights) -> float:
    """J of one run (module docstring)."""
    rms, energy, chattering = metrics["rms_tcp_mm"], metrics["energy_J"], metrics["chattering_Nm_per_s"]
    if not (np.isfinite(rms) and np.isfinite(energy) and np.isfinite(chattering)) \
            or max(metrics["max_x_mm"], metrics["max_y_mm"], metrics["max_z_mm"]) > 1e3 * DIVERGED:
        return PENALTY
    return rms + weights.energy * energy / duration + weights.chattering * chattering


class CannotWin(Exception):  # noqa: N818 - a signal, not an error: the run's J is known to lose
    """Raised inside a run whose candidate's J is already known to exceed what it must beat."""


class PartialScore:
    """A lower bound on one run's J from the part simulated so far. Every term of J only grows as the run goes
    on: the sum of squared TCP errors, of |tau q_dot| dt and of the arm torque's variation, each divided by its
    whole-run count or duration (``experiments/metrics.py``'s definitions). A TCP error already beyond
    ``DIVERGED`` means ``PENALTY``."""

    def __init__(self, duration: float, weights: Weights) -> None:
        self.samples = max(math.ceil(duration * CONTROL_RATE - 1e-6), 2)   # the loop's periods (``follow``)
        self.duration, self.weights = duration, weights
        self.squared_error = self.work = self.variation = 0.0
        self.diverged = False
        self.rows = 0               # log rows counted so far (errors and variation; work up to the one before)

    def update(self, log: LoopLog) -> float:
        """Count the rows ``log`` gained since the last call; the bound."""
        n = len(log.time)
        if n > self.rows:
            error = np.array(log.tcp_true[self.rows:n]) - np.array(log.tcp_desired[self.rows:n])
            self.squared_error += float(np.sum(error ** 2))
            self.diverged |= bool(np.abs(error).max() > DIVERGED)
            first = max(self.rows - 1, 0)
            torque = np.array(log.torque[first:n])
            self.variation += float(np.sum(np.abs(np.diff(torque[:, N_WHEELS:], axis=0))))
            dt = np.diff(np.array(log.time[first:n]))
            self.work += float(np.sum(np.abs(torque[:-1] * np.array(log.velocity[first:n - 1])) * dt[:, None]))
            self.rows = n
        return self.bound()

    def bound(self) -> float:
        if self.diverged:
            return PENALTY
        return (1e3 * np.sqrt(self.squared_error / self.samples) + self.weights.energy * self.work / self.duration
                + self.weights.chattering * self.variation / ((self.samples - 1) / CONTROL_RATE))


@dataclass
class Evaluation:
    values: NDArray[np.float64]                 # J per point, the mean over the trajectories (a bound if cut)
    scores: NDArray[np.float64]                 # J per point and trajectory (NaN where not run to the end)
    metrics: list[list[dict[str, float]]]       # per point and trajectory ({} for a failed or cut run)
    cut: NDArray[np.bool_]                      # per point: stopped once its J could no longer beat its bound


def evaluate_point(mode: str, x: NDArray, trajectories: list[Scenario], robot: RobotConfig, weights: Weights,
                   seed: int, base: ControllerSettings | None, bound: float, identified: str | None = None
                   ) -> tuple[float, list[float], list[dict[str, float]], bool]:
    """(J, J per trajectory, metrics per trajectory, cut) of one point, its trajectories run in turn, with the
    model feed-forward (hybrid law, PID + feed-forward) on ``identified``'s arm when given. Once the
    J done so far plus the running trajectory's ``PartialScore`` exceeds ``bound``, the rest is not run and J
    is that lower bound (cut): the caller only needs J exactly where it is below ``bound``."""
    settings, m = settings_at(mode, x, base), len(trajectories)
    variant = Variant(mode, mode, pid_feedforward=settings.pid_feedforward)
    scores: list[float] = []
    metrics: list[dict[str, float]] = []
    for trajectory in trajectories:
        done, partial = sum(scores), PartialScore(trajectory.duration, weights)

        def watch(log: LoopLog, done: float = done, partial: PartialScore = partial) -> None:
            if (done + partial.update(log)) / m > bound * (1 + 1e-9) + 1e-12:    # not a rounding's doubt
                raise CannotWin

        try:
            run = simulate(Case(trajectory, variant, trajectory.duration, seed, settings, deployed_planner()), robot,
                           identified, watch=watch).metrics
        except CannotWin:
            missing = m - len(scores)
            return (done + partial.bound()) / m, scores + [np.nan] * missing, metrics + [{}] * missing, True
        except (ValueError, ArithmeticError, RuntimeError):     # a gain set that drives the plant non-finite
            run = {}
        scores.append(score(run, trajectory.duration, weights) if run else PENALTY)
        metrics.append(run)
    return sum(scores) / m, scores, metrics, False


def evaluate(mode: str, points: NDArray, trajectories: list[Scenario], robot: RobotConfig, weights: Weights,
             seed: int, workers: Workers | ClusterWorkers | None = None, base: ControllerSettings | None = None,
             bounds: NDArray | None = None, identified: str | None = None) -> Evaluation:
    """J of every point over ``trajectories``, one point per task on ``workers`` (default: a pool for this
    call); a point whose J exceeds its ``bounds`` entry (default: none) may be cut (``evaluate_point``)."""
    points = np.atleast_2d(points)
    if workers is None:
        with Workers(len(points)) as own:
            return evaluate(mode, points, trajectories, robot, weights, seed, own, base, bounds, identified)
    bounds = np.full(len(points), np.inf) if bounds is None else np.asarray(bounds, dtype=float)
    futures = [workers.pool.submit(evaluate_point, mode, x, trajectories, robot, weights, seed, base, float(b),
                                   identified)
               for x, b in zip(points, bounds, strict=True)]
    values, scores, metrics, cut = zip(*(f.result() for f in futures), strict=True)
    return Evaluation(np.array(values), np.array(scores), list(metrics), np.array(cut))
