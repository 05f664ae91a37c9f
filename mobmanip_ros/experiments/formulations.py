"""``experiments formulations``: the two task-priority formulations side by side (issue 21 item 4).

``successive`` is the paper's Eq. 24-25 as printed, ``recursive`` exact task priority
(``core/arbitration.py``). Each run below is made under both, every other planner and controller option as
configured (config/task_arbitration.yaml and ``--planner-params``, config/hybrid_controller.yaml's law):

* **slip, external pose** and **slip, odometry**: the slip experiment's two hybrid runs. ``rms_mm`` and
  ``max_mm``: the TCP error inside the 0.8-slip windows, what slip rejection is judged on; ``time_s``: the
  recovery after the windows (``experiments/metrics.py``).
* **arc**: the arc experiment; the TCP error over the run; ``time_s``: its settling time.
* **far goal**: a goal 1.5 m ahead and 0.1 m down on the offline loop (planner, controller and the fake
  hardware's plant). ``rms_mm``: the TCP's distance from the goal after it is held for 1 s; ``time_s``: from
  the goal to the start of that hold.
* **switching: <goal>**: the planner-only goal sequence of ``experiments switching``; ``rms_mm``: the TCP error
  at the end; ``time_s``: time to goal.

``platform_share``: the share of the TCP's path the platform's carriage makes, sum(v_c . v) / sum(|v|^2) over the
run, v the true TCP velocity and v_c the platform's twist at the TCP (closed-loop rows, from the true poses), or
the wheels' part of J_R1 q_dot (switching rows). ``--short F`` shortens the slip and arc runs (the goals are
not shortened). Written as ``formulations.csv``, ``.md`` and ``.png``.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.arbitration import FORMULATIONS, PlannerParameters
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.experiments import switching
from mobmanip_ros.experiments.cluster import ClusterWorkers
from mobmanip_ros.experiments.runner import CaseResult, Workers, experiment_loop, run_cases
from mobmanip_ros.experiments.scenarios import cases

COLUMNS = ("scenario", "formulation", "rms_mm", "max_mm", "time_s", "platform_share")
FAR_GOAL = (1.5, 0.0, -0.1)       # m from the TCP at home
FAR_GOAL_TIMEOUT = 45.0           # s
HOLD = 1.0                        # s a goal must stay reached


@dataclass(frozen=True)
class Row:
    scenario: str
    formulation: str
    rms_mm: float
    max_mm: float
    time_s: float
    platform_share: float

    def values(self) -> list[str]:
        return [self.scenario, self.formulation, *(_number(v) for v in (self.rms_mm, self.max_mm, self.time_s,
                                                                       self.platform_share))]


def _number(value: float) -> str:
    return f"{value:.3f}" if math.isfinite(value) else ""


def platform_share(time: NDArray, base: NDArray, tcp: NDArray) -> float:
    """sum(v_c . v) / sum(|v|^2): v the TCP's velocity, v_c the platform's twist (x, y, yaw) at the TCP, both by
    finite differences of the poses."""
    dt = np.diff(time)[:, None]
    v = np.diff(tcp, axis=0) / dt
    twist = np.diff(base, axis=0) / dt
    r = tcp[:-1, :2] - base[:-1, :2]
    carriage = np.column_stack([twist[:, 0] - twist[:, 2] * r[:, 1], twist[:, 1] + twist[:, 2] * r[:, 0]])
    speed2 = float(np.sum(v * v))
    return float(np.sum(carriage * v[:, :2]) / speed2) if speed2 > 0 else math.nan


def _trajectory_row(result: CaseResult) -> Row:
    log, metrics = result.log, result.metrics
    share = platform_share(log["time"], log["base_true"], log["tcp_true"])
    formulation = result.case.planner.priority_formulation
    if result.case.scenario.name == "slip":
        slipping = np.any(log["slip"] > 0.5, axis=1)
        error = np.linalg.norm(log["tcp_true"] - log["tcp_desired"], axis=1)[slipping]
        where = "external pose" if result.case.variant.localisation == "external" else "odometry"
        return Row(f"slip, {where}", formulation, metrics["rms_tcp_in_slip_mm"], 1e3 * float(error.max()),
                   metrics["recovery_s"], share)
    error = np.linalg.norm(log["tcp_true"] - log["tcp_desired"], axis=1)
    return Row(result.case.scenario.name, formulation, metrics["rms_tcp_mm"], 1e3 * float(error.max()),
               metrics["settling_s"], share)


def far_goal(robot: RobotConfig, settings: ControllerSettings, planner: PlannerParameters, identified: str) -> Row:
    """The far goal on the offline loop, held for ``HOLD`` s (or until ``FAR_GOAL_TIMEOUT``)."""
    loop = experiment_loop(robot, settings, planner, identified)
    goal = loop.plant.tcp_position() + np.array(FAR_GOAL)
    log = loop.run([goal], FAR_GOAL_TIMEOUT, settle=HOLD).arrays()
    reached = log["state"] == "reached"
    held = len(reached) - int(np.argmin(reached[::-1])) if not reached.all() else 0
    done = log["time"][held] - log["time"][0] if reached[-1] else math.nan
    error = 1e3 * float(np.linalg.norm(log["tcp_true"][-1] - goal))
    return Row("far goal", planner.priority_formulation, error, math.nan, done,
               platform_share(log["time"], log["base_true"], log["tcp_true"]))


def experiment(robot: RobotConfig, folder: Path, planner: PlannerParameters, settings: ControllerSettings,
               short: float | None, seed: int, identified: str | None, jobs: int | None = None,
               show_progress: bool = True, workers: Workers | ClusterWorkers | None = None) -> str:
    """Every row under both formulations (the trajectories on ``workers``, default a local pool of ``jobs``); the
    Markdown table, with the CSV and PNG in ``folder``."""
    variants = {f: replace(planner, priority_formulation=f) for f in FORMULATIONS}
    todo = [c for f in FORMULATIONS
            for c in cases(["slip", "arc"], short, seed, {"hybrid": settings}, variants[f], identified is not None)
            if c.variant.mode == "hybrid" and c.variant.model != "nominal"]
    rows = [_trajectory_row(r) for r in run_cases(todo, robot, identified, jobs, show_progress, workers)]
    for f in FORMULATIONS:
        rows.append(far_goal(robot, settings, variants[f], identified or ""))
        goals, _ = switching.run(robot, variants[f])
        rows += [Row(f"switching: {g.goal}", f, g.tcp_error_mm, math.nan, g.time_to_goal, g.platform_share)
                 for g in goals]
    order = {scenario: i for i, scenario in enumerate(dict.fromkeys(r.scenario for r in rows))}
    rows.sort(key=lambda r: (order[r.scenario], FORMULATIONS.index(r.formulation)))
    with open(folder / "formulations.csv", "w", newline="") as f:
        csv.writer(f).writerows([COLUMNS, *(r.values() for r in rows)])
    plot(rows, folder / "formulations.png")
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(r.values()) + " |" for r in rows]
    table = "\n".join(lines)
    (folder / "formulations.md").write_text("# Task-priority formulations side by side\n\n" + table
                                            + "\n\n![formulations](formulations.png)\n")
    return table


def plot(rows: list[Row], path: Path) -> None:
    """Per scenario, both formulations: the TCP error and the time, as bars."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scenarios = list(dict.fromkeys(r.scenario for r in rows))
    by = {(r.scenario, r.formulation): r for r in rows}
    x = np.arange(len(scenarios))
    fig, axes = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    labels = {"successive": "Eq. 24-25 (paper)", "recursive": "exact priority"}
    for k, f in enumerate(FORMULATIONS):
        for ax, field in zip(axes, ("rms_mm", "time_s"), strict=True):
            values = [getattr(by[s, f], field) if (s, f) in by else math.nan for s in scenarios]
            ax.bar(x + (k - 0.5) * 0.4, values, 0.4, label=labels[f])
    axes[0].set_yscale("log")
    axes[0].set_ylabel("TCP error (mm)\nRMS in the windows / run,\nfinal for goals")
    axes[1].set_ylabel("time (s)\nrecovery / settling /\ntime to goal")
    axes[1].set_xticks(x, scenarios, rotation=25, ha="right", fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    fig.suptitle("Task-priority formulations: the paper's Eq. 24-25 and exact priority", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
