"""The planner the experiments and the tuner run, configured as task_arbitration is: config/task_arbitration.yaml,
then the user's params files, turned into ``PlannerParameters`` by ``control.planning`` (the node's own path); and
the controller law the robot runs, config/hybrid_controller.yaml's, for the comparison's deployed row."""
from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import asdict, fields
from typing import Any

from mobmanip_ros.control.planning import planner_parameters
from mobmanip_ros.core.arbitration import PlannerParameters
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.graph import params_from_file

NODE = "task_arbitration"


def node_parameters(files: Sequence[str] = ()) -> dict[str, Any]:
    """task_arbitration's parameters as a launch with ``files`` gives them: config/task_arbitration.yaml, then
    each file's ``/**`` and task_arbitration sections, later ones winning."""
    values: dict[str, Any] = {}
    for path in (str(config_file(f"{NODE}.yaml")), *files):
        common, per_node = params_from_file(path)
        values |= common | per_node.get(NODE, {})
    return values


def planner_settings(values: Mapping[str, Any] | None = None) -> PlannerParameters:
    """The planner's parameters from task_arbitration's ``values`` (default: ``node_parameters()``), a value
    they leave out at the node's default (``PlannerParameters``', which the node declares)."""
    defaults = PlannerParameters()
    merged = {f.name: getattr(defaults, f.name) for f in fields(defaults) if f.name != "switching"}
    merged |= asdict(defaults.switching) | dict(node_parameters() if values is None else values)
    return planner_parameters(merged, merged["posture"])


@functools.cache
def deployed_planner() -> PlannerParameters:
    """``planner_settings()``: the planner as config/task_arbitration.yaml configures the robot's (read once)."""
    return planner_settings()


@functools.cache
def deployed_controller() -> ControllerSettings:
    """The law as config/hybrid_controller.yaml sets it on the robot (its gains and extensions: the coupled
    feedback inertia, the surface integral), where the §5 rows run the paper's law (``ControllerSettings``'
    defaults). Its feed-forward is the file's ``identified_parameters``: the nominal model as shipped."""
    return controller_settings_from_file(str(config_file("hybrid_controller.yaml")))


def controller_settings_from_file(path: str) -> ControllerSettings:
    """The law and gains of a params file's hybrid_controller section (a tuned file, the robot's config);
    ``ValueError`` if it has none."""
    _, per_node = params_from_file(path)
    if "hybrid_controller" not in per_node:
        raise ValueError(f"{path}: no hybrid_controller section")
    return ControllerSettings.from_parameters(per_node["hybrid_controller"])
