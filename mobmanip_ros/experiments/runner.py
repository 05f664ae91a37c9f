"""Run experiment cases, in parallel over the machine's cores, with one progress bar over simulated time."""
from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.control.stack import StackOptions, build_control_stack
from mobmanip_ros.core.arbitration import PlannerParameters
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.experiments.cluster import ClusterWorkers
from mobmanip_ros.experiments.metrics import run_metrics
from mobmanip_ros.experiments.scenarios import (
    CONTROL_RATE,
    LATENCY,
    PHYSICS_STEP,
    Case,
    slip_windows,
)
from mobmanip_ros.sim.closed_loop import (
    COMPUTE_PARTS,
    LoopLog,
    OfflineLoop,
    fake_hardware_plant,
)
from mobmanip_ros.sim.disturbances import SlipSchedule


@dataclass
class CaseResult:
    case: Case
    log: dict[str, NDArray]
    metrics: dict[str, float]
    wall_time: float            # s spent simulating
    step_time_median: float     # s per control period (all of it), median over 1 s chunks
    cpu_time: float             # s of this process's CPU time spent simulating (wall time less other load)

    @property
    def compute_median(self) -> dict[str, float]:
        """Median s per control period of each of ``COMPUTE_PARTS``."""
        return dict(zip(COMPUTE_PARTS, np.median(self.log["compute_time"], axis=0).tolist(), strict=True))


def experiment_loop(robot: RobotConfig, settings: ControllerSettings, planner: PlannerParameters, identified: str,
                    **options: Any) -> OfflineLoop:
    """The offline loop every experiment runs: the control stack at the deployment's rate (``identified``: the
    arm model file of the hybrid feed-forward, "" for the nominal one), the fake hardware's plant and physics step,
    the deployment's latency; ``options`` go to ``OfflineLoop`` (slip, localisation, noise, seed)."""
    stack = build_control_stack(robot, settings, StackOptions(rate=CONTROL_RATE), identified)
    return OfflineLoop(robot, stack, fake_hardware_plant(), delay=LATENCY, planner_params=planner,
                       physics_step=PHYSICS_STEP, **options)


def simulate(case: Case, robot: RobotConfig, identified: str | None = None,
             progress: Callable[[float], None] | None = None,
             watch: Callable[[LoopLog], None] | None = None) -> CaseResult:
    """One case, start to end, seeded by ``case.seed`` (noise, slip). ``watch(log)`` sees the log once per
    simulated second and may end the run by raising (``tuning.objective`` stops a run that cannot win)."""
    scenario = case.scenario
    use_identified = (identified and (case.variant.mode == "hybrid" or case.variant.pid_feedforward)
                      and case.variant.model == "identified")
    rng = np.random.default_rng(case.seed)
    slip = SlipSchedule(np.full(4, scenario.slip_ratio), slip_windows(scenario, case.duration), scenario.slip_noise,
                        rng)
    loop = experiment_loop(robot, case.settings, case.planner, identified if use_identified else "", slip=slip.at,
                           localisation=case.variant.localisation, wheel_velocity_noise=scenario.hub_speed_noise,
                           seed=case.seed + 1, estimate_traction=case.variant.estimate_traction)
    trajectory = scenario.trajectory(case.duration, loop.plant.tcp_pose())
    chunk_times: list[float] = []
    last = [time.perf_counter()]

    def report(done: float) -> None:
        now = time.perf_counter()
        chunk_times.append((now - last[0]) / CONTROL_RATE)
        last[0] = now
        if progress is not None:
            progress(done)
        if watch is not None:
            watch(running)

    running = LoopLog()
    start, cpu_start = time.perf_counter(), time.process_time()
    log = loop.follow(trajectory, case.duration, running, report).arrays()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    return CaseResult(case, log, run_metrics(log), wall, float(np.median(chunk_times)) if chunk_times else wall, cpu)


_PROGRESS = None


def _init_worker(progress) -> None:
    global _PROGRESS
    _PROGRESS = progress


def _run_indexed(args: tuple[int, Case, RobotConfig, str | None]) -> CaseResult:
    """One case on a worker, reporting its progress in its slot of the local pool's shared values (a cluster's
    worker has none)."""
    index, case, robot, identified = args

    def progress(done: float) -> None:
        _PROGRESS[index] = done
    return simulate(case, robot, identified, None if _PROGRESS is None else progress)


class Workers:
    """A pool of worker processes, kept across calls of ``run_cases`` (a PSO's generations), each reporting its
    progress in one of ``slots`` shared values (at most that many cases per call)."""

    def __init__(self, slots: int, jobs: int | None = None) -> None:
        self.jobs = max(1, min(jobs or os.cpu_count() or 1, slots))
        # Workers come from a fork server, a fresh single-threaded process with this module preloaded: forking
        # the caller itself would copy whatever threads it runs (rclpy executors, DDS), which is unsafe.
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        self.progress = context.Array("d", slots, lock=False)
        self.pool = ProcessPoolExecutor(self.jobs, mp_context=context, initializer=_init_worker,
                                        initargs=(self.progress,))

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: object) -> None:
        self.pool.shutdown(cancel_futures=True)


def open_workers(slots: int, jobs: int | None = None, scheduler: str | None = None) -> Workers | ClusterWorkers:
    """The local pool (``jobs`` processes), or with ``scheduler`` the Dask cluster there
    (``cluster.ClusterWorkers``; ``cluster.ClusterError`` if it cannot be used)."""
    if scheduler is None:
        return Workers(slots, jobs)
    return ClusterWorkers(scheduler)


def run_cases(cases: Sequence[Case], robot: RobotConfig, identified: str | None = None, jobs: int | None = None,
              show_progress: bool = True, workers: Workers | ClusterWorkers | None = None) -> list[CaseResult]:
    """Every case, ``jobs`` at a time (default: one per core) on ``workers`` (default: a pool for this call), in
    the order given."""
    if workers is None:
        with Workers(len(cases), jobs) as own:
            return run_cases(cases, robot, identified, jobs, show_progress, own)
    from tqdm import tqdm

    progress = workers.progress          # simulated s of each running case (None on a cluster: by finished case)
    if progress is not None:
        if len(cases) > len(progress):
            raise ValueError(f"{len(cases)} cases for a pool of {len(progress)} progress slots")
        for i in range(len(cases)):
            progress[i] = 0.0
    total = sum(c.duration for c in cases)
    futures = [workers.pool.submit(_run_indexed, (i, c, robot, identified))
               for i, c in enumerate(cases)]
    if show_progress:
        with tqdm(total=round(total), unit="sim s", desc="experiments") as bar:
            while not all(f.done() for f in futures):
                time.sleep(0.5)
                done = sum(c.duration if f.done() else 0.0 if progress is None else progress[i]
                           for i, (c, f) in enumerate(zip(cases, futures, strict=True)))
                bar.update(round(done) - bar.n)
            bar.update(round(total) - bar.n)
    return [f.result() for f in futures]
