"""``ros2 run mobmanip_ros mobmanip_tune MODE -o OUT``: PSO over a control law's gains, as the paper tunes its
sliding surface.

MODE is hybrid, smc or pid (``tuning/objective.py`` gives each one's search space and the objective:
RMS TCP error plus weighted mean mechanical power and chattering index). The swarm starts from the package
defaults (the paper's §5 gains, or the default PID), evaluates each generation in parallel on one pool of
worker processes (one per core, kept across generations) over the training trajectories, and the best gains
are then compared with the defaults on held-out trajectories. Every candidate's mean RMS error and
chattering index give the trade-off between them: its Pareto front (no candidate is better in both).
Writes OUT/tuned_MODE.yaml (a hybrid_controller parameters file: ``ros2 run mobmanip_ros hybrid_controller
--ros-args --params-file OUT/tuned_MODE.yaml``, or ``experiments --controller-params``), OUT/tune_MODE.md
(the report), OUT/tune_MODE.csv (every candidate) and OUT/tune_MODE.png (convergence, trade-off, held-out).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.robot_config import RobotConfig, load_robot_config
from mobmanip_ros.experiments.cluster import ClusterError
from mobmanip_ros.experiments.runner import open_workers
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.parameters import nested
from mobmanip_ros.tuning.objective import (
    PENALTY,
    SPACES,
    Evaluation,
    Weights,
    evaluate,
    settings_at,
    start_point,
    trajectory_set,
)
from mobmanip_ros.tuning.pso import PsoOptions, PsoResult, minimise

HELD_OUT_SEED_OFFSET = 1000
"""Held-out trajectories are drawn from seed + this, so they never coincide with the training ones."""
DEFAULT_DURATION = 6.0
"""s per trajectory: long enough for a 1.5 s ramp, a cruise and a turn or a whole vertical circle."""
CANDIDATE_COLUMNS = ("generation", "J", "rms_tcp_mm", "chattering_Nm_per_s", "mean_power_W", "complete")
"""Per candidate; J is a lower bound where ``complete`` is 0 (stopped once it could not beat its particle's best)."""


@dataclass
class Candidates:
    """Every candidate the swarm evaluated: its generation, J and the means of its runs' metrics (NaN where cut)."""

    rows: list[tuple[float, ...]] = field(default_factory=list)

    def add(self, generation: int, evaluation: Evaluation, duration: float) -> None:
        for value, scores, runs, cut in zip(evaluation.values, evaluation.scores, evaluation.metrics, evaluation.cut,
                                            strict=True):
            if cut:
                self.rows.append((generation, float(value), np.nan, np.nan, np.nan, 0.0))
            elif np.max(scores) >= PENALTY:
                self.rows.append((generation, np.inf, np.nan, np.nan, np.nan, 1.0))
            else:
                self.rows.append((generation, float(value), *(float(np.mean([r[k] for r in runs])) for k in
                                                               ("rms_tcp_mm", "chattering_Nm_per_s")),
                                  float(np.mean([r["energy_J"] for r in runs])) / duration, 1.0))

    @property
    def table(self) -> np.ndarray:
        return np.array(self.rows, dtype=float)

    def generation_means(self) -> list[float]:
        """Mean J per generation over its candidates evaluated to the end that did not diverge."""
        t = self.table
        return [float(np.mean(t[(t[:, 0] == g) & np.isfinite(t[:, 2]), 1])) for g in np.unique(t[:, 0])]

    def cut_share(self) -> float:
        return float(np.mean(self.table[:, 5] == 0))

    def pareto_front(self) -> np.ndarray:
        """The rows evaluated to the end that no other beats in both RMS error and chattering, by RMS error."""
        t = self.table[np.isfinite(self.table[:, 2])]
        t = t[np.lexsort((t[:, 3], t[:, 2]))]
        front, best_chattering = [], np.inf
        for row in t:
            if row[3] < best_chattering:
                front.append(row)
                best_chattering = row[3]
        return np.array(front).reshape(-1, len(CANDIDATE_COLUMNS))


def plot(result: PsoResult, candidates: Candidates, held_start: np.ndarray, held_best: np.ndarray, mode: str,
         path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4))
    a.plot(range(len(result.history)), result.history, "o-", label="best")
    a.plot(range(len(result.history)), candidates.generation_means(), "s--", ms=3, label="mean (run to the end)")
    if result.start_value is not None:
        a.axhline(result.start_value, color="tab:red", ls="--", label="defaults")
    a.set_yscale("log")
    a.set_xlabel("generation")
    a.set_ylabel("J (training)")
    a.set_title(f"PSO convergence, {mode}", fontsize=10)
    a.legend(fontsize=8)
    t, front = candidates.table, candidates.pareto_front()
    b.scatter(t[:, 2], t[:, 3], s=6, c=t[:, 0], cmap="viridis", alpha=0.6, label="candidates (colour: generation)")
    b.plot(front[:, 2], front[:, 3], "r.-", label="Pareto front")
    b.plot(*t[0, 2:4], "k^", ms=9, label="defaults")
    best = t[np.nanargmin(t[:, 1])]
    b.plot(best[2], best[3], "g*", ms=14, label="tuned (least J)")
    b.set_xscale("log")
    b.set_yscale("log")
    b.set_xlabel("RMS TCP error (mm), mean over training")
    b.set_ylabel("chattering index (N m/s)")
    b.set_title("trade-off: tracking error vs chattering", fontsize=10)
    b.legend(fontsize=7)
    x = np.arange(len(held_start))
    c.bar(x - 0.2, held_start, 0.4, label="defaults", color="tab:red")
    c.bar(x + 0.2, held_best, 0.4, label="tuned", color="tab:green")
    c.set_xticks(x, [f"held-out {i + 1}" for i in x])
    c.set_yscale("log")
    c.set_ylabel("J")
    c.set_title("held-out trajectories", fontsize=10)
    c.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=sorted(SPACES))
    parser.add_argument("-o", "--output", default="tuning_out", help="output folder")
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--train", type=int, default=3, help="training trajectories")
    parser.add_argument("--held-out", type=int, default=3, help="held-out trajectories")
    parser.add_argument("--duration", type=float, default=DEFAULT_DURATION, help="s per trajectory")
    parser.add_argument("--energy-weight", type=float, default=Weights().energy,
                        help="mm of RMS TCP error one watt of mean mechanical power is worth")
    parser.add_argument("--chattering-weight", type=float, default=Weights().chattering,
                        help="mm of RMS TCP error one N m/s of chattering index is worth")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run every evaluation on the Dask cluster of this scheduler (tcp://HOST:8786) instead "
                             "of a local pool; same results, bit for bit")
    parser.add_argument("--identified", default=None,
                        help="identify's arm file for the model feed-forward (hybrid, pid --feedforward); "
                             "default: the nominal model")
    parser.add_argument("--feedforward", action="store_true",
                        help="pid only: the PID plus the model's feed-forward (pid.feedforward)")
    args = parser.parse_args(argv)
    if args.feedforward and args.mode != "pid":
        parser.error("--feedforward is the PID's (the hybrid law has its own; plain SMC has none)")
    if args.scheduler and args.jobs:
        parser.error("--jobs sizes the local pool; a cluster's workers are its own (dask worker --nworkers)")
    base = ControllerSettings(args.mode, pid_feedforward=args.feedforward)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot_config(config_file("robot.yaml"))
    weights = Weights(args.energy_weight, args.chattering_weight)
    train = trajectory_set(args.seed, args.train, args.duration)
    held = trajectory_set(args.seed + HELD_OUT_SEED_OFFSET, args.held_out, args.duration)
    options = PsoOptions(args.particles, args.iterations, seed=args.seed)
    candidates = Candidates()
    start = time.perf_counter()
    try:
        result, check = swarm(args, options, train, held, robot, weights, base, candidates)
    except ClusterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    held_values = check.values
    per_start, per_best = check.scores
    wall = time.perf_counter() - start
    tuned = settings_at(args.mode, result.best_position, base)
    params_file = out / f"tuned_{args.mode}.yaml"
    what = (" + feed-forward" if args.feedforward else "") + f" on {args.identified or 'the nominal model'}"
    header = (f"# tune {args.mode}{what}: PSO {options.particles} particles x {options.iterations} generations, seed "
              f"{args.seed}; training J {result.start_value:.4g} -> {result.best_value:.4g}; held-out J "
              f"{held_values[0]:.4g} -> {held_values[1]:.4g}\n")
    section = {"/**/hybrid_controller": {"ros__parameters": nested(tuned.to_parameters())}}    # any namespace
    params_file.write_text(header + yaml.safe_dump(section, sort_keys=False))
    np.savetxt(out / f"tune_{args.mode}.csv", candidates.table, delimiter=",", header=",".join(CANDIDATE_COLUMNS),
               comments="")
    report = report_text(args, options, weights, result, candidates, SPACES[args.mode].names, held, check, wall)
    (out / f"tune_{args.mode}.md").write_text(report)
    plot(result, candidates, per_start, per_best, args.mode, out / f"tune_{args.mode}.png")
    print(report)
    print(f"tune: wrote {params_file}, {out / f'tune_{args.mode}.md'}, {out / f'tune_{args.mode}.csv'}, "
          f"{out / f'tune_{args.mode}.png'}", file=sys.stderr)
    return 0


def swarm(args: argparse.Namespace, options: PsoOptions, train: list, held: list, robot: RobotConfig,
          weights: Weights, base: ControllerSettings, candidates: Candidates) -> tuple[PsoResult, Evaluation]:
    """The PSO over the training trajectories, then the defaults and the best on the held-out ones, every
    evaluation on the local pool or the cluster (``ClusterError`` if it cannot be used)."""
    from tqdm import tqdm

    with open_workers(options.particles, args.jobs, args.scheduler) as workers, \
            tqdm(total=options.particles * (options.iterations + 1), unit="candidate", desc=f"tune {args.mode}") as bar:
        def objective(points: np.ndarray, bounds: np.ndarray) -> np.ndarray:
            evaluation = evaluate(args.mode, points, train, robot, weights, args.seed, workers, base, bounds,
                                  args.identified)
            candidates.add(len(candidates.rows) // options.particles, evaluation, args.duration)
            bar.update(len(points))
            return evaluation.values

        space = SPACES[args.mode]
        result = minimise(objective, np.array(space.lower), np.array(space.upper), options,
                          start=start_point(args.mode),
                          progress=lambda g, best: bar.set_postfix(generation=g, best=f"{best:.3f}"), bounded=True)
        check = evaluate(args.mode, np.vstack([start_point(args.mode), result.best_position]), held, robot, weights,
                         args.seed, workers, base, identified=args.identified)
    return result, check


def report_text(args: argparse.Namespace, options: PsoOptions, weights: Weights, result: PsoResult,
                candidates: Candidates, names: tuple[str, ...], held: list, check: Evaluation, wall: float) -> str:
    """The Markdown report: objective and budget, the gains, the trade-off's front, the held-out comparison."""
    lines = [f"# PSO tuning of {args.mode}{' + feed-forward' if args.feedforward else ''}", "",
             f"Model of the feed-forward: {args.identified or 'the nominal one'}.", "",
             f"Objective: RMS TCP error (mm) + {weights.energy} x mean mechanical power (W) + {weights.chattering} x "
             f"chattering index (N m/s), mean over {args.train} training trajectories of {args.duration:g} s. "
             f"{options.particles} particles x {options.iterations} generations ({result.evaluations} candidates, "
             f"{result.evaluations * args.train} runs) in {wall:.0f} s; {100 * candidates.cut_share():.0f} % of the "
             "candidates were stopped once they could no longer beat their particle's best (a lower bound of J "
             "already above it: the swarm's path is the same as with every run to its end).", "",
             "| gain | default | tuned |", "|---|---|---|"]
    lines += [f"| {n} | {a:.4g} | {b:.4g} |" for n, a, b in zip(names, start_point(args.mode), result.best_position,
                                                               strict=True)]
    lines += ["", f"Training J: defaults {result.start_value:.4g}, tuned {result.best_value:.4g}.", "",
              "Trade-off (training means): the Pareto front of RMS TCP error against chattering index over the "
              f"candidates run to the end ({100 * (1 - candidates.cut_share()):.0f} % of them).", "",
              "| RMS TCP (mm) | chattering (N m/s) | mean power (W) | J | generation |",
              "|---|---|---|---|---|"]
    front = candidates.pareto_front()
    for row in front[np.unique(np.linspace(0, len(front) - 1, min(len(front), 12)).round().astype(int))]:
        lines.append(f"| {row[2]:.4g} | {row[3]:.4g} | {row[4]:.4g} | {row[1]:.4g} | {int(row[0])} |")
    lines += ["", "| held-out trajectory | J defaults | J tuned | RMS TCP defaults (mm) | RMS TCP tuned (mm) | "
              "chattering defaults (N m/s) | chattering tuned (N m/s) | energy defaults (J) | energy tuned (J) |",
              "|---|---|---|---|---|---|---|---|---|"]
    for k, scenario in enumerate(held):
        a, b = check.metrics[0][k], check.metrics[1][k]
        cells = [f"{m.get(key, np.nan):.4g}" for key in ("rms_tcp_mm", "chattering_Nm_per_s", "energy_J")
                 for m in (a, b)]
        lines.append(f"| {scenario.title} | {check.scores[0][k]:.4g} | {check.scores[1][k]:.4g} | "
                     + " | ".join(cells) + " |")
    held_values = check.values
    lines += ["", f"Held-out mean J: defaults {held_values[0]:.4g}, tuned {held_values[1]:.4g} "
              f"({'better' if held_values[1] < held_values[0] else 'NOT better'})."]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
