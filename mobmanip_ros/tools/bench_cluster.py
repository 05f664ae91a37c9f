"""``ros2 run mobmanip_ros mobmanip_bench_cluster``: what an evaluation costs on each backend of ``tune`` and
``experiments``.

On the local process pool and on a Dask cluster (``--scheduler ADDRESS``, or a local one of ``--workers``
single-thread worker processes started here), measures: the round trip of an empty task (its median over
``--tasks``), one PSO evaluation (a candidate of ``tune smc`` on one training path of ``--duration`` s), and a
generation of ``--particles`` such evaluations at once. Prints each backend's per-task overhead as a share of
an evaluation, the wall and CPU time of the generation, and the PSO's projected wall time for more workers
(the measured evaluation and overhead; no communication beyond that).
"""
from __future__ import annotations

import argparse
import math
import os
import time
from contextlib import ExitStack
from statistics import median

import numpy as np
from tqdm import tqdm

from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.experiments.runner import open_workers
from mobmanip_ros.resources import config_file
from mobmanip_ros.tuning.objective import SPACES, Weights, evaluate, evaluate_point, start_point, trajectory_set


def nothing() -> None:
    """The empty task."""


def round_trips(workers, tasks: int) -> list[float]:
    """s from submit to result of ``tasks`` empty tasks, one at a time."""
    times = []
    for _ in tqdm(range(tasks), desc="empty tasks", leave=False):
        start = time.perf_counter()
        workers.pool.submit(nothing).result()
        times.append(time.perf_counter() - start)
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scheduler", default=None, help="an existing cluster (default: start a local one)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local pool and local cluster size")
    parser.add_argument("--tasks", type=int, default=200, help="empty tasks per backend")
    parser.add_argument("--particles", type=int, default=30)
    parser.add_argument("--duration", type=float, default=6.0, help="s of the training path (tune's default)")
    parser.add_argument("--generations", type=int, default=30, help="for the projection")
    parser.add_argument("--train", type=int, default=3, help="training paths, for the projection")
    args = parser.parse_args(argv)
    robot = load_robot_config(config_file("robot.yaml"))
    path = trajectory_set(0, 1, args.duration)
    point = np.asarray(start_point("smc"))
    points = np.array([np.clip(point * (1 + 0.1 * k), SPACES["smc"].lower, SPACES["smc"].upper)
                       for k in range(args.particles)])
    base = ControllerSettings("smc")
    rows = []
    with ExitStack() as stack:
        if args.scheduler is None:
            from distributed import LocalCluster
            cluster = stack.enter_context(LocalCluster(n_workers=args.workers, threads_per_worker=1, processes=True,
                                                       dashboard_address=None))
            args.scheduler = cluster.scheduler_address
        for name, scheduler in (("local pool", None), ("Dask", args.scheduler)):
            with open_workers(args.particles, args.workers if scheduler is None else None, scheduler) as workers:
                round_trips(workers, 3)                                           # warm: imports, connections
                trip = median(round_trips(workers, args.tasks))
                start = time.perf_counter()
                workers.pool.submit(evaluate_point, "smc", point, path, robot, Weights(), 0, base, math.inf).result()
                single = time.perf_counter() - start
                start = time.perf_counter()
                evaluate("smc", points, path, robot, Weights(), 0, workers, base)
                generation = time.perf_counter() - start
                rows.append((name, workers.jobs, trip, single, generation))
    print(f"\nPSO evaluation: one smc candidate on one {args.duration:g} s path; a generation of {args.particles}.")
    print("| backend | workers | empty task (ms) | one evaluation (s) | overhead per task | generation (s) |")
    print("|---|---|---|---|---|---|")
    for name, jobs, trip, single, generation in rows:
        print(f"| {name} | {jobs} | {1e3 * trip:.2f} | {single:.2f} | {100 * trip / single:.2f} % | "
              f"{generation:.1f} |")
    print(f"\nProjected wall time of a {args.particles} x {args.generations} x {args.train} PSO (the generation's "
          "evaluations shared evenly, each plus its backend's empty-task overhead):")
    print("| backend | workers | projected PSO (min) |")
    print("|---|---|---|")
    for name, jobs, trip, _single, generation in rows:
        evaluation = generation * jobs / args.particles            # s per evaluation as a worker sees it, loaded
        for n in (1, 2, 8, 32):
            per_generation = math.ceil(args.particles / n) * (evaluation * args.train + trip)
            print(f"| {name} | {n} | {per_generation * (args.generations + 1) / 60:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
