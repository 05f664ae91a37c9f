"""``experiments switching`` (issue 13 item 1): the goal sequence crosses every criterion of §3.3, and psi
shapes the motion with the paper's Eq. 24-25 where exact priority leaves it unchanged."""
from __future__ import annotations

import csv

from mobmanip_ros.experiments.configuration import deployed_planner
from mobmanip_ros.experiments.switching import GOALS, experiment


def test_every_criterion_acts_and_psi_shapes_the_motion_with_the_papers_formulation(tmp_path, robot_config) -> None:
    experiment(robot_config, tmp_path, deployed_planner())
    assert (tmp_path / "switching.png").stat().st_size > 10_000
    rows = list(csv.DictReader(open(tmp_path / "switching.csv")))
    assert [r["goal"] for r in rows] == [g.name for g in GOALS] * 2
    by = {(r["formulation"], r["goal"]): r for r in rows}
    seen = " ".join(r["criteria seen"] for r in rows if r["formulation"] == "successive")
    for reason in ("out of the arm's reach", "within reach", "near a singularity", "took too long"):
        assert reason in seen, reason
    for goal in GOALS:                      # the paper's formulation reaches every goal, within 2 mm
        row = by["successive", goal.name]
        assert row["time to goal (s)"] != "never" and float(row["TCP error (mm)"]) < 2.0, row
    far = GOALS[0].name
    # Exact priority: the platform carries the TCP the whole way; the paper's: psi hands part to the arm.
    assert float(by["recursive", far]["platform share of the TCP path"]) > 0.95
    assert float(by["successive", far]["platform share of the TCP path"]) < 0.8
