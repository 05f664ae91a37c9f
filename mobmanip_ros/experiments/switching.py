"""``experiments switching``: what psi of Eq. 26 does to the motion, for both task-priority formulations.

The planner alone (``core.arbitration``, its reference integrating itself at 250 Hz, as the nodes step it)
goes through a goal sequence that crosses every criterion of §3.3:

1. **far**: 1.6 m ahead, out of the arm's reach (Eq. 27: platform first) until the platform has carried the
   shoulder close enough (TCP first);
2. **within reach**: 0.27 m back towards the platform, sideways and up, TCP first;
3. **near a singular posture**: 0.9 m ahead of the shoulder with the platform held where it is, so the arm
   stretches towards its elbow singularity (Eq. 28's mu grows: platform first);
4. **long motion**: 0.45 m within reach with ``max_tcp_time`` lowered to 1.5 s, so the motion-time
   criterion hands the priority to the platform part-way.

(Criteria thresholds changed for one goal are ``GOALS``' overrides, each with its reason.)

Over time: psi, D_TCP-M and D_C-M (Eq. 27), mu (Eq. 28) and the share of the TCP's velocity the platform
makes (its wheels' part of J_R1 q_dot, projected on the TCP's velocity). Per goal: time to goal and the
TCP error at the end. Written as ``switching.png`` and ``switching.md`` / ``.csv``.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from mobmanip_ros.core.arbitration import FORMULATIONS, PlannerParameters, WholeBodyPlanner
from mobmanip_ros.core.kinematics import N_WHEELS
from mobmanip_ros.core.models import whole_body_kinematics
from mobmanip_ros.core.robot_config import RobotConfig

RATE = 250.0
GOAL_TIMEOUT = 25.0      # s per goal
SETTLE = 0.5             # s a goal must stay reached
MAX_TCP_TIME = 1.5       # s: low enough for the fourth goal to trip the motion-time criterion


@dataclass
class GoalRow:
    formulation: str
    goal: str
    time_to_goal: float          # s (nan: not reached)
    tcp_error_mm: float
    platform_share: float        # of the TCP's path, made by the platform
    psi_min: float
    psi_max: float
    reasons: str                 # the criteria that held psi during the goal


@dataclass
class Trace:
    time: list[float] = field(default_factory=list)
    psi: list[float] = field(default_factory=list)
    d_tcp: list[float] = field(default_factory=list)
    d_c: list[float] = field(default_factory=list)
    mu: list[float] = field(default_factory=list)
    platform_share: list[float] = field(default_factory=list)
    goal_starts: list[float] = field(default_factory=list)


def planner_for(robot: RobotConfig, params: PlannerParameters) -> WholeBodyPlanner:
    pl = robot.platform
    limits = np.concatenate([np.full(N_WHEELS, pl.wheel_velocity_limit), robot.arm.velocity_limit])
    planner = WholeBodyPlanner(whole_body_kinematics(robot), params, limits, robot.arm.position_limit)
    planner.reset(np.zeros(N_WHEELS), robot.arm.home_posture, np.zeros(3))
    return planner


@dataclass(frozen=True)
class GoalSpec:
    name: str
    offset: tuple[float, float, float]    # m, forward, left, up (platform heading) from the TCP or the shoulder
    origin: str                           # "tcp" or "shoulder"
    hold_platform: bool = False           # the platform goal given as where it is (the arm alone must reach)
    switching: dict = field(default_factory=dict)     # SwitchingParameters overrides for this goal


GOALS = (
    GoalSpec("far (out of reach)", (1.6, 0.0, -0.1), "tcp"),
    GoalSpec("within reach", (-0.2, 0.15, 0.1), "tcp"),
    # mu_max lowered: at the default 400 (an axis ratio of 20) the arm would be within a few mm of full
    # stretch; reach raised so that the reach criterion does not act first.
    GoalSpec("near a singular posture (arm stretched)", (0.9, 0.0, 0.0), "shoulder", hold_platform=True,
             switching={"mu_max": 30.0, "mu_hysteresis": 5.0, "reach": 1.2}),
    GoalSpec("long motion (time criterion)", (0.45, 0.0, 0.1), "shoulder", switching={"max_tcp_time": MAX_TCP_TIME}),
)


def target_of(planner: WholeBodyPlanner, goal: GoalSpec) -> np.ndarray:
    """The goal's offset (forward, left, up in the platform's heading) from the TCP or the shoulder."""
    yaw = planner.base_pose[2]
    c, s = np.cos(yaw), np.sin(yaw)
    dx, dy, dz = goal.offset
    offset = np.array([c * dx - s * dy, s * dx + c * dy, dz])
    origin = planner.tcp_pose().translation if goal.origin == "tcp" else planner.shoulder_position(planner.base_pose)
    return origin + offset


def tcp_velocity_split(planner: WholeBodyPlanner) -> tuple[float, float]:
    """(TCP speed, the share of the TCP's velocity the wheels make along it: J_R1's wheel columns; nan at
    rest)."""
    j1 = planner.kin.task_jacobians_unchecked(planner.base_pose, planner.position[N_WHEELS:])[:3]
    by_wheels = j1[:, :N_WHEELS] @ planner.velocity[:N_WHEELS]
    tcp = j1 @ planner.velocity
    speed2 = float(tcp @ tcp)
    return float(np.sqrt(speed2)), (float(by_wheels @ tcp / speed2) if speed2 > 1e-8 else float("nan"))


def run(robot: RobotConfig, params: PlannerParameters) -> tuple[list[GoalRow], Trace]:
    """The goal sequence on a planner with ``params`` (each goal's criteria overrides on top of its own)."""
    planner = planner_for(robot, params)
    formulation = params.priority_formulation
    dt, t = 1.0 / RATE, 0.0
    trace, rows = Trace(), []
    for goal in GOALS:
        name = goal.name
        planner.switch.params = replace(params.switching, **goal.switching)
        rotation = planner.tcp_pose().rotation
        target = target_of(planner, goal)
        planner.set_goal(target, rotation, base_pose=planner.base_pose.copy() if goal.hold_platform else None)
        trace.goal_starts.append(t)
        t0, reached_since, done_at = t, None, float("nan")
        path = platform_path = 0.0
        psis, reasons = [], []
        while t - t0 < GOAL_TIMEOUT:
            status = planner.step(dt)
            t += dt
            speed, share = tcp_velocity_split(planner)
            if np.isfinite(share):
                path += speed * dt
                platform_path += share * speed * dt
            for series, value in ((trace.time, t), (trace.psi, status.psi), (trace.d_tcp, status.tcp_distance),
                                  (trace.d_c, status.platform_distance), (trace.mu, status.mu),
                                  (trace.platform_share, share)):
                series.append(value)
            psis.append(status.psi)
            if status.priority not in reasons:
                reasons.append(status.priority)
            if status.state == "reached":
                reached_since = reached_since if reached_since is not None else t
                if t - reached_since >= SETTLE:
                    done_at = reached_since - t0
                    break
            else:
                reached_since = None
        error = float(np.linalg.norm(planner.tcp_pose().translation - target))
        rows.append(GoalRow(formulation, name, done_at, 1e3 * error, platform_path / path if path else float("nan"),
                            min(psis), max(psis), "; ".join(reasons)))
    return rows, trace


def plot(traces: dict[str, Trace], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(5, 1, figsize=(10, 11), sharex=False)
    styles = {"successive": "-", "recursive": "--"}
    for formulation, tr in traces.items():
        t, style = np.array(tr.time), styles[formulation]
        label = {"successive": "Eq. 24-25 (paper)", "recursive": "exact priority"}[formulation]
        axes[0].plot(t, tr.psi, style, label=label)
        axes[1].plot(t, tr.d_tcp, style, label=f"D_TCP-M, {label}")
        axes[1].plot(t, tr.d_c, style, label=f"D_C-M, {label}")
        axes[2].semilogy(t, tr.mu, style, label=label)
        axes[3].plot(t, tr.platform_share, style, label=label)
        for start in tr.goal_starts:
            for ax in axes[:4]:
                ax.axvline(start, color="0.8", lw=0.8)
    axes[0].set_ylabel("psi (1: TCP first)")
    axes[1].set_ylabel("distance (m)")
    axes[2].set_ylabel("mu (Eq. 28)")
    axes[3].set_ylabel("platform share\nof TCP velocity")
    axes[3].set_ylim(-0.5, 1.5)
    axes[3].set_xlabel("time (s); grey lines: a new goal")
    for ax in axes[:4]:
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    axes[4].axis("off")
    axes[4].text(0.0, 0.9, "goals: " + " -> ".join(g.name for g in GOALS), fontsize=8, transform=axes[4].transAxes)
    fig.suptitle("§3 task switching: psi and what it does, paper's formulation vs exact priority", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


COLUMNS = ("formulation", "goal", "time to goal (s)", "TCP error (mm)", "platform share of the TCP path",
           "psi min", "psi max", "criteria seen")


def write(rows: list[GoalRow], folder: Path) -> str:
    values = [(r.formulation, r.goal, f"{r.time_to_goal:.2f}" if np.isfinite(r.time_to_goal) else "never",
               f"{r.tcp_error_mm:.2f}", f"{r.platform_share:.2f}", f"{r.psi_min:.2f}", f"{r.psi_max:.2f}", r.reasons)
              for r in rows]
    with open(folder / "switching.csv", "w", newline="") as f:
        csv.writer(f).writerows([COLUMNS, *values])
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(v) + " |" for v in values]
    return "\n".join(lines)


def experiment(robot: RobotConfig, folder: Path, params: PlannerParameters) -> str:
    """Both formulations through the goal sequence, every other planner option as ``params`` has it; the table
    (Markdown), with the PNG and CSV in ``folder``."""
    rows, traces = [], {}
    for formulation in FORMULATIONS:
        mine, traces[formulation] = run(robot, replace(params, priority_formulation=formulation))
        rows += mine
    plot(traces, folder / "switching.png")
    table = write(rows, folder)
    (folder / "switching.md").write_text("# §3 task switching, both formulations\n\n" + table
                                         + "\n\n![switching](switching.png)\n")
    return table
