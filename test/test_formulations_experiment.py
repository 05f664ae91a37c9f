"""``experiments formulations`` (issue 21 item 4) and ``--planner-params``: the formulation and every planner
option through task_arbitration's own configuration, checked as the node checks it; a strict table."""
from __future__ import annotations

import csv
import math
import subprocess
import sys

import pytest

from mobmanip_ros.core.arbitration import PlannerParameters
from mobmanip_ros.experiments.configuration import node_parameters, planner_settings
from mobmanip_ros.tools import experiments

COLUMNS = ["scenario", "formulation", "rms_mm", "max_mm", "time_s", "platform_share"]


def run_tool(*args: str, expect: int = 0) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", experiments.__name__, *args], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == expect, done.stderr[-2000:]
    return done


def params_file(tmp_path, **values) -> str:
    lines = ["task_arbitration:", "  ros__parameters:"] + [f"    {k}: {v}" for k, v in values.items()]
    path = tmp_path / "planner.yaml"
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def test_the_planner_is_configured_as_the_node_is(tmp_path) -> None:
    """config/task_arbitration.yaml's values, then a user's file on top; what neither sets, the node's default."""
    deployed = planner_settings()
    assert deployed.priority_formulation == "successive" and deployed.switching.reach == 0.7
    assert deployed.floor_clearance == PlannerParameters().floor_clearance          # not a node parameter
    path = params_file(tmp_path, priority_formulation="recursive", reach=0.75, tcp_gain=2.0)
    mine = planner_settings(node_parameters([path]))
    assert (mine.priority_formulation, mine.switching.reach, mine.tcp_gain) == ("recursive", 0.75, 2.0)
    assert mine.base_max_speed == deployed.base_max_speed


@pytest.mark.parametrize(("values", "said"), [({"priority_formulaton": "successive"}, "no parameter"),
                                              ({"tcp_gain": 8}, "decimal point"),
                                              ({"reach": -1.0}, "not allowed")])
def test_a_bad_planner_file_is_refused_with_the_reason(tmp_path, values, said) -> None:
    done = run_tool("switching", "-o", str(tmp_path), "--planner-params", params_file(tmp_path, **values), expect=2)
    assert said in done.stderr


def test_both_formulations_on_every_run_in_a_strict_table(tmp_path) -> None:
    run_tool("formulations", "-o", str(tmp_path), "--short", "0.02", "--quiet", "--nominal")
    with open(tmp_path / "formulations.csv") as f:
        reader = csv.reader(f)
        assert next(reader) == COLUMNS
        rows = [dict(zip(COLUMNS, r, strict=True)) for r in reader]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    assert scenarios[:4] == ["slip, external pose", "slip, odometry", "arc", "far goal"]
    assert len([s for s in scenarios if s.startswith("switching: ")]) == 4
    assert [r["formulation"] for r in rows] == ["successive", "recursive"] * len(scenarios)
    by = {(r["scenario"], r["formulation"]): r for r in rows}
    for formulation in ("successive", "recursive"):
        # Odometry cannot see slip; an external pose with the traction estimated from it can.
        external, odometry = by["slip, external pose", formulation], by["slip, odometry", formulation]
        assert float(external["rms_mm"]) < float(odometry["rms_mm"]) / 3, (external, odometry)
        assert float(external["max_mm"]) >= float(external["rms_mm"])
        far = by["far goal", formulation]
        assert math.isfinite(float(far["time_s"])) and float(far["rms_mm"]) < 6.0, far    # reached and held
        assert 0.5 < float(far["platform_share"]) <= 1.05, far     # the platform carried the TCP most of the way
    assert (tmp_path / "formulations.png").stat().st_size > 20_000
    assert "Task-priority formulations" in (tmp_path / "summary.md").read_text()
