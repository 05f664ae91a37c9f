"""``ros2 run mobmanip_ros mobmanip_bench_experiments``: how fast the §5 experiments simulate, and how that scales.

Runs the slip experiment's hybrid case (the longest, 300 s at full length) at several lengths, one
at a time (so the runs do not share a core), and prints: wall time, simulated seconds per wall second
(multiples of real time, of wall and of CPU time), the median cost per control period of the whole loop
(over 1 s chunks) and of its parts (``closed_loop.COMPUTE_PARTS``: trajectory sample and tracking,
measured inputs and traction, planner step, control law, logging, plant), and the memory of the run's
log; with ``--repeat N`` each figure is the median of N runs (the machine may be shared). Then the whole
experiment set on all cores, the way ``experiments`` runs it.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from statistics import median

from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.experiments.configuration import deployed_planner
from mobmanip_ros.experiments.runner import run_cases, simulate
from mobmanip_ros.experiments.scenarios import SCENARIOS, cases
from mobmanip_ros.resources import config_file
from mobmanip_ros.sim.closed_loop import COMPUTE_PARTS


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--lengths", type=float, nargs="*", default=[0.1, 0.333, 1.0],
                        help="fractions of the slip experiment's 300 s")
    parser.add_argument("--skip-all", action="store_true", help="skip the run of every experiment on all cores")
    parser.add_argument("--repeat", type=int, default=1, help="runs per length; the table gives their medians")
    args = parser.parse_args(argv)
    robot = load_robot_config(config_file("robot.yaml"))
    print("| simulated (s) | wall (s) | x real time | x real time (CPU) | per period (ms) | "
          + " | ".join(f"{part} (ms)" for part in COMPUTE_PARTS) + " | log (MB) |")
    print("|---" * (6 + len(COMPUTE_PARTS)) + "|")
    for fraction in args.lengths:
        case = cases(["slip"], fraction, 1, {}, deployed_planner())[0]
        results = [simulate(case, robot) for _ in range(max(1, args.repeat))]
        wall = median(r.wall_time for r in results)
        cpu = median(r.cpu_time for r in results)
        period = median(r.step_time_median for r in results)
        parts = " | ".join(f"{1e3 * median(r.compute_median[part] for r in results):.3f}" for part in COMPUTE_PARTS)
        megabytes = sum(a.nbytes for a in results[0].log.values()) / 1e6
        print(f"| {case.duration:.0f} | {wall:.1f} | {case.duration / wall:.2f} | {case.duration / cpu:.2f} | "
              f"{1e3 * period:.3f} | {parts} | {megabytes:.1f} |", flush=True)
    if not args.skip_all:
        todo = cases(list(SCENARIOS), None, 1, {}, deployed_planner())
        start = time.perf_counter()
        results = run_cases(todo, robot, show_progress=False)
        wall = time.perf_counter() - start
        simulated = sum(c.duration for c in todo)
        busy = sum(r.wall_time for r in results)
        print(f"\nall experiments: {len(todo)} runs, {simulated:.0f} s simulated in {wall:.0f} s wall on "
              f"{os.cpu_count()} cores ({simulated / wall:.2f}x real time; {busy:.0f} s of worker time, "
              f"{busy / wall:.2f} cores busy)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
