"""/diagnostics as diagnostic_updater and diagnostic_aggregator expect it (issue 12, item 8): every status
of the running stack is named "<node>: <task>", per-drive statuses carry "<channel>:<node id>" as their
hardware_id, and config/diagnostic_aggregator.yaml puts each status in exactly one group (matched as
GenericAnalyzer matches: startswith / contains)."""
from __future__ import annotations

import re
import time

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from harness import sim_graph

from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.launcher import PROCESS_ONLY, STACK

pytestmark = pytest.mark.live

ANALYZERS = yaml.safe_load(config_file("diagnostic_aggregator.yaml").read_text())["/**/analyzers"]["ros__parameters"]
NOT_IN_THE_SIM = {"recording"}           # bag_recorder's group: no recorder runs in this graph


def groups(name: str) -> list[str]:
    out = []
    for group, spec in ANALYZERS.items():
        if not isinstance(spec, dict):
            continue
        assert spec["type"] == "diagnostic_aggregator/GenericAnalyzer", group
        if any(name.startswith(p) for p in spec.get("startswith", [])) or \
                any(c in name for c in spec.get("contains", [])):
            out.append(group)
    return out


def test_every_status_of_the_stack_is_named_by_node_and_task_and_has_one_group() -> None:
    with sim_graph() as g:
        g.probe.record("/diagnostics", DiagnosticArray)
        g.wait_for(lambda: g.nodes["hybrid_controller"].mode == "active", 10.0, "the stack up")
        time.sleep(1.5)
        statuses = {s.name: s for _, a in g.probe.messages["/diagnostics"] for s in a.status}
        # Each node's publisher keeps only its newest array, as diagnostic_updater's does (history depth 1; the
        # graph's endpoint info does not carry the depth, the publishers do).
        depths = {(name, p.qos_profile.depth) for name, node in g.nodes.items() for p in node.publishers
                  if p.topic_name == "/diagnostics"}
    assert {name for name, _ in depths} == set(STACK) - set(PROCESS_ONLY), depths
    assert all(depth == 1 for _, depth in depths), depths
    pattern = re.compile(rf"^({'|'.join(STACK)}): \S.*$")
    assert all(pattern.match(name) for name in statuses), sorted(statuses)
    assert {name.split(":")[0] for name in statuses} == set(STACK) - set(PROCESS_ONLY), "every node reports"
    matched = {name: groups(name) for name in statuses}
    assert {n: m for n, m in matched.items() if len(m) != 1} == {}
    used = {m[0] for m in matched.values()}
    assert used == {g for g, spec in ANALYZERS.items() if isinstance(spec, dict)} - NOT_IN_THE_SIM
    drives = [s for name, s in statuses.items() if ": drive " in name]
    assert len(drives) == 10
    assert all(re.fullmatch(r"\S+:\d+", s.hardware_id) for s in drives), [s.hardware_id for s in drives]


def test_the_recorder_reports_in_its_group(tmp_path) -> None:
    from mobmanip_ros.nodes.bag_recorder import BagRecorder
    from mobmanip_ros.ros.graph import RosGraph
    with RosGraph([BagRecorder], {"output": str(tmp_path / "bag"), "topics": ["/nothing"]}) as g:
        g.probe.record("/diagnostics", DiagnosticArray)
        g.wait_for(lambda: g.probe.latest("/diagnostics") is not None, 5.0, "a recorder status")
        names = {s.name for _, a in g.probe.messages["/diagnostics"] for s in a.status}
    assert names == {"bag_recorder: recording"} and groups("bag_recorder: recording") == ["recording"]
