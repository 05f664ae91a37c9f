"""``ros2 run mobmanip_ros mobmanip_experiments [name ...] -o OUT``: the paper's §5 experiments on the simulated robot.

Experiments (all by default): slip, arc, feedforward, comparison (``experiments/scenarios.py`` says
what each runs); asked by name: ``switching`` runs §3's task switching through every criterion with both
task-priority formulations (``experiments/switching.py``), and ``formulations`` the slip, arc, far-goal and
switching runs under both formulations (``experiments/formulations.py``). They use the same core and plant
code as the nodes, stepped faster than real time without a ROS graph, in parallel over the machine's
cores. Each writes PNG figures and a table (CSV and Markdown) into OUT, and OUT/summary.md collects
them; ``--bag`` also writes every run as an MCAP bag. Runs are seeded: the same seed gives the same
numbers. ``--short 0.1`` runs every experiment at a tenth of its length (CI). ``--controller-params``
takes the files ``tune`` writes. The planner is configured as task_arbitration is: config/task_arbitration.yaml,
then each ``--planner-params`` file (ROS params files, the node's section; for example
``priority_formulation: successive``), every value checked as the node checks it.

The hybrid law's feed-forward is identified first, as the paper does (§4.1 before §5): an excitation is
played on the fake hardware's plant and identified (``experiments/identification.py``, about 30 s; the
model and its report go to OUT/identification/), and the comparison keeps a row of the hybrid law on the
nominal model. ``--identified FILE`` uses a file ``identify`` wrote instead; ``--nominal`` skips the
identification and runs the hybrid law on the nominal model.
"""
from __future__ import annotations

import argparse
import contextlib
import sys
import time
from pathlib import Path

from mobmanip_ros.core.arbitration import PlannerParameters
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.robot_config import RobotConfig, load_robot_config
from mobmanip_ros.experiments import formulations, plots, switching
from mobmanip_ros.experiments.cluster import ClusterError, ClusterWorkers
from mobmanip_ros.experiments.configuration import (
    NODE,
    controller_settings_from_file,
    node_parameters,
    planner_settings,
)
from mobmanip_ros.experiments.identification import identify_offline
from mobmanip_ros.experiments.report import write_table
from mobmanip_ros.experiments.runner import CaseResult, run_cases
from mobmanip_ros.experiments.scenarios import PID_FEEDFORWARD_KEY, SCENARIOS, Scenario, cases
from mobmanip_ros.nodes.task_arbitration import SPECS as PLANNER_SPECS
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.graph import params_from_file

SWITCHING, FORMULATIONS = "switching", "formulations"
ASKED_BY_NAME = (SWITCHING, FORMULATIONS)


def load_controller_params(paths: list[str]) -> dict[str, ControllerSettings]:
    """Controller settings per mode from hybrid_controller parameter files (a PID file with pid.feedforward
    gives the PID + feed-forward row's gains, not the PID's)."""
    out = {}
    for path in paths:
        settings = controller_settings_from_file(path)
        out[PID_FEEDFORWARD_KEY if settings.mode == "pid" and settings.pid_feedforward else settings.mode] = settings
    return out


def load_planner_params(paths: list[str]) -> PlannerParameters:
    """The planner as task_arbitration would run with ``paths``; a parameter the node does not have, or a value it
    would refuse, raises ``ValueError`` naming it."""
    specs = {spec.name: spec for spec in PLANNER_SPECS}
    for path in paths:
        common, per_node = params_from_file(path)
        for name, value in (common | per_node.get(NODE, {})).items():
            spec = specs.get(name)
            if spec is None:
                raise ValueError(f"{path}: task_arbitration has no parameter {name!r}")
            if not isinstance(value, spec.element_type) or not spec.accepts(value):
                raise spec.rejection(NODE, value)
    return planner_settings(node_parameters(paths))


def figures(scenario: Scenario, results: list[CaseResult], joint_names: tuple[str, ...], out: Path) -> list[Path]:
    """The scenario's PNGs; the actuator figures show the first run."""
    written = []
    name = scenario.name
    if "path" in scenario.figures:
        written.append(out / f"{name}_path.png")
        plots.plot_path(results, written[-1], scenario.title)
    if "error" in scenario.figures:
        written.append(out / f"{name}_error.png")
        plots.plot_error(results, written[-1], scenario.title)
    if "wheels" in scenario.figures:
        written += plots.plot_wheels(results[0], out, name, results[0].case.variant.label)
    if "arm" in scenario.figures:
        written += plots.plot_arm(results[0], joint_names, out, name, results[0].case.variant.label)
    if "feedforward" in scenario.figures:
        written.append(out / f"{name}_torques.png")
        plots.plot_feedforward(results[0], joint_names, written[-1], scenario.title)
    return written


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*", default=list(SCENARIOS),
                        help=f"experiments, of {[*SCENARIOS, *ASKED_BY_NAME]}")
    parser.add_argument("-o", "--output", default="experiments_out", help="output folder")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--short", type=float, default=None, help="fraction of each experiment's length to run")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run every experiment's runs on the Dask cluster of this scheduler (tcp://HOST:8786) "
                             "instead of a local pool; same tables, bit for bit")
    parser.add_argument("--bag", action="store_true", help="also write every run as an MCAP bag")
    parser.add_argument("--controller-params", nargs="*", default=[], help="tuned hybrid_controller files")
    parser.add_argument("--planner-params", nargs="*", default=[], help="task_arbitration params files")
    feedforward = parser.add_mutually_exclusive_group()
    feedforward.add_argument("--identified", default=None,
                             help="identified-arm file for the hybrid feed-forward (default: identify one first)")
    feedforward.add_argument("--nominal", action="store_true", help="the hybrid feed-forward on the nominal model")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in SCENARIOS and n not in ASKED_BY_NAME]
    if unknown:
        print(f"experiments: unknown {unknown}; choose from {[*SCENARIOS, *ASKED_BY_NAME]}", file=sys.stderr)
        return 2
    if args.scheduler and args.jobs:
        parser.error("--jobs sizes the local pool; a cluster's workers are its own (dask worker --nworkers)")
    if args.short is not None and not 0 < args.short <= 1:
        print(f"experiments: --short must be in (0, 1], got {args.short}", file=sys.stderr)
        return 2
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot_config(config_file("robot.yaml"))
    try:
        settings = load_controller_params(args.controller_params)
        planner = load_planner_params(args.planner_params)
    except (OSError, ValueError) as exc:
        print(f"experiments: {exc}", file=sys.stderr)
        return 2
    try:
        with ClusterWorkers(args.scheduler) if args.scheduler else contextlib.nullcontext() as workers:
            return run(args, out, robot, settings, planner, workers)
    except ClusterError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


def run(args: argparse.Namespace, out: Path, robot: RobotConfig, settings: dict[str, ControllerSettings],
        planner: PlannerParameters, workers: ClusterWorkers | None) -> int:
    """The asked experiments into ``out``, their runs on ``workers`` (None: a local pool per experiment)."""
    summary_head: list[str] = []
    if SWITCHING in args.names:
        args.names.remove(SWITCHING)
        table = switching.experiment(robot, out, planner)
        print(f"\n§3 task switching\n{table}")
        summary_head = ["## §3 task switching, both formulations", "", table, "![switching](switching.png)", ""]
    identified, model_line = args.identified, "The hybrid law's feed-forward: the nominal model."
    if args.identified:
        model_line = f"The hybrid law's feed-forward: `{args.identified}`."
    elif args.names and not args.nominal:
        path, result = identify_offline(robot, out / "identification", progress=None if args.quiet else _progress)
        identified = str(path)
        model_line = (f"The hybrid law's feed-forward: identified first (`identification/{path.name}`, report "
                      f"`identification/{path.with_suffix('.md').name}`), held-out NMSE per joint "
                      + ", ".join(f"{x:.4f}" for x in result.nmse_test) + ".")
        print(f"experiments: {model_line}", file=sys.stderr)
    if FORMULATIONS in args.names:
        args.names.remove(FORMULATIONS)
        table = formulations.experiment(robot, out, planner, settings.get("hybrid", ControllerSettings("hybrid")),
                                        args.short, args.seed, identified, args.jobs, not args.quiet, workers)
        print(f"\nTask-priority formulations\n{table}")
        summary_head += ["## Task-priority formulations side by side", "", table,
                         "![formulations](formulations.png)", ""]
    todo = cases(args.names, args.short, args.seed, settings, planner, identified=identified is not None)
    start = time.perf_counter()
    results = run_cases(todo, robot, identified, args.jobs, not args.quiet, workers)
    wall = time.perf_counter() - start
    summary = [f"# §5 experiments (seed {args.seed}{', short ' + str(args.short) if args.short else ''})", "",
               f"{len(results)} runs, {sum(r.case.duration for r in results):.0f} s simulated in {wall:.0f} s. "
               + model_line, "", *summary_head]
    for name in args.names:
        scenario = SCENARIOS[name]
        mine = [r for r in results if r.case.scenario.name == name]
        table = write_table(mine, out, name)
        pngs = figures(scenario, mine, robot.arm.joint_names, out)
        summary += [f"## {scenario.title}", "", table, *(f"![{p.stem}]({p.name})" for p in pngs), ""]
        print(f"\n{scenario.title}\n{table}")
        if args.bag:
            from mobmanip_ros.experiments.bag_export import write_run_bag
            for r in mine:
                write_run_bag(out / f"{r.case.slug}_bag", r, robot.actuator_names)
    (out / "summary.md").write_text("\n".join(summary))
    print(f"experiments: wrote {out}/summary.md ({wall:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
