"""The launch files, checked statically (the `launch` package is not installable here, issue 12 item 5):
they parse, every substitution is one launch knows and every `$(var)` is declared, every executable is
an entry point of setup.py (or robot_state_publisher's), every params file exists and is installed,
every parameter set by name is one the node declares, every remap names a topic of the stack, and the
robot description the launch files run `export_urdf` for is a URDF with the robot's joints."""
from __future__ import annotations

import contextlib
import io
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from test_wheel_install import console_scripts

from mobmanip_ros.nodes import fake_hardware, hybrid_controller, platform_guard, task_arbitration, wheel_odometry
from mobmanip_ros.ros import topics
from mobmanip_ros.ros.activation import MANAGED as MANAGED_NODES
from mobmanip_ros.ros.can_feedback_node import FEEDBACK_SPECS
from mobmanip_ros.ros.managed import INITIAL_STATE_SPEC
from mobmanip_ros.ros.parameters import CAN_SPECS
from mobmanip_ros.tools import export_urdf

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.yaml"))
SUBSTITUTION = re.compile(r"\$\((\S+)(?: ([^)]*))?\)")
PACKAGE_SHARE = "$(find-pkg-share mobmanip_ros)/"
OTHER_EXECUTABLES = {("robot_state_publisher", "robot_state_publisher"),
                     ("joint_state_publisher", "joint_state_publisher"), ("diagnostic_aggregator", "aggregator_node")}
AGGREGATOR_NODE = "analyzers"
"""The node diagnostic_aggregator's aggregator_node creates (``Aggregator::Aggregator``), in the launch's namespace."""
MANAGED = [INITIAL_STATE_SPEC]
DECLARED = {"fake_hardware": fake_hardware.specs() + MANAGED, "hybrid_controller": hybrid_controller.SPECS + MANAGED,
            "task_arbitration": task_arbitration.SPECS, "wheel_odometry": CAN_SPECS + FEEDBACK_SPECS
            + wheel_odometry.SPECS + MANAGED, "arm_joint_state": CAN_SPECS + FEEDBACK_SPECS + MANAGED,
            "platform_guard": platform_guard.SPECS, "mobmanip_activate": []}
STACK_TOPICS = {v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str)}


def entry_points() -> set[str]:
    return set(console_scripts())


def actions(path: Path) -> list[tuple[str, dict]]:
    document = yaml.safe_load(path.read_text())
    assert list(document) == ["launch"], path
    out = []
    for action in document["launch"]:
        assert len(action) == 1, action
        [(kind, body)] = action.items()
        assert kind in ("arg", "node"), kind
        out.append((kind, body))
    return out


def strings(node: object):
    if isinstance(node, dict):
        for v in node.values():
            yield from strings(v)
    elif isinstance(node, list):
        for v in node:
            yield from strings(v)
    elif isinstance(node, str):
        yield node


def expand(value: str, args: dict[str, str]) -> str:
    """``value`` with `$(var)` replaced by the argument's default and the package share by the repo root."""
    value = SUBSTITUTION.sub(lambda m: args[m.group(2)] if m.group(1) == "var" else m.group(0), value)
    return value.replace(PACKAGE_SHARE, f"{ROOT}/")


def test_there_are_a_robot_and_a_sim_launch_file_and_they_are_installed() -> None:
    assert [p.name for p in LAUNCH_FILES] == ["robot.launch.yaml", "sim.launch.yaml"]
    assert '(f"share/{PACKAGE}/launch", glob("launch/*.launch.yaml"))' in (ROOT / "setup.py").read_text()


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_substitutions_and_arguments(path: Path) -> None:
    acts = actions(path)
    args = {body["name"]: str(body.get("default", "")) for kind, body in acts if kind == "arg"}
    for _kind, body in acts:
        for text in strings(body):
            for m in SUBSTITUTION.finditer(text):
                name, argument = m.group(1), m.group(2)
                assert name in ("var", "find-pkg-share", "command"), m.group(0)
                if name == "var":
                    assert argument in args, f"{path.name}: $(var {argument}) is not declared"
                if name == "find-pkg-share":
                    assert argument == "mobmanip_ros", m.group(0)
                if name == "command":
                    words = argument.strip("'").split()
                    assert words[:3] == ["ros2", "run", "mobmanip_ros"] and words[3] in entry_points(), argument


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_nodes_executables_params_files_parameters_and_remaps(path: Path) -> None:
    acts = actions(path)
    args = {body["name"]: str(body.get("default", "")) for kind, body in acts if kind == "arg"}
    executables = entry_points()
    for kind, node in acts:
        if kind != "node":
            continue
        if node["pkg"] != "mobmanip_ros":
            assert (node["pkg"], node["exec"]) in OTHER_EXECUTABLES, node
            continue
        assert node["exec"] in executables, node["exec"]
        declared = {spec.name for spec in DECLARED[node["exec"]]}
        for param in node.get("param", []):
            if "from" in param:
                file = Path(expand(param["from"], args))
                assert file.is_file() and file.parent == ROOT / "config", param["from"]
                assert isinstance(yaml.safe_load(file.read_text()), dict), file
            else:
                assert param["name"] in declared, f"{node['exec']} declares no {param['name']}"
        for remap in node.get("remap", []):
            assert remap["from"] in STACK_TOPICS, remap
            target = expand(remap["to"], args)
            assert target in STACK_TOPICS | {topics.RVIZ_GOAL}, remap


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
@pytest.mark.parametrize("namespace", ["", "/r1"])
def test_the_aggregator_runs_with_the_stacks_analyzers_in_any_namespace(path: Path, namespace: str) -> None:
    aggregators = [body for kind, body in actions(path) if kind == "node" and body["pkg"] == "diagnostic_aggregator"]
    assert len(aggregators) == 1
    [param] = aggregators[0]["param"]
    assert param["from"] == f"{PACKAGE_SHARE}config/diagnostic_aggregator.yaml"
    sections = yaml.safe_load((ROOT / "config" / "diagnostic_aggregator.yaml").read_text())
    # rcl's rule for a params file's node key: "/**/" matches any namespace, a bare name only the root one.
    node = f"{namespace}/{AGGREGATOR_NODE}"
    matching = [key for key in sections if key == node or key.lstrip("/") == node.lstrip("/")
                or (key.startswith("/**/") and node.endswith("/" + key[4:]))]
    assert matching, f"no section of diagnostic_aggregator.yaml reaches {node}"
    assert sections[matching[0]]["ros__parameters"]["path"] == "MobileManipulator"


def test_the_robot_description_the_launch_files_publish_is_the_robots_urdf(robot_config) -> None:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert export_urdf.main([]) == 0
    robot = ET.fromstring(out.getvalue())
    joints = {j.get("name") for j in robot.iter("joint") if j.get("type") != "fixed"}
    assert set(robot_config.arm.joint_names) <= joints
    assert set(robot_config.platform.wheel_names) <= joints


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_activation_is_explicit_and_in_order(path: Path) -> None:
    """Every managed node starts inactive (its own config or the stack's), and only ``activate`` arms: on the
    robot when the operator asks for it (activate:=true, false by default), in the sim for every managed node
    it starts, drives first."""
    acts = actions(path)
    args = {body["name"]: str(body.get("default", "")) for kind, body in acts if kind == "arg"}
    nodes = [body for kind, body in acts if kind == "node" and body["pkg"] == "mobmanip_ros"]
    for node in nodes:
        if node["exec"] in MANAGED_NODES:
            files = [Path(expand(p["from"], args)) for p in node.get("param", []) if "from" in p]
            states = [v for f in files for section in yaml.safe_load(f.read_text()).values()
                      for k, v in (section.get("ros__parameters") or {}).items() if k == "initial_state"]
            effective = states[-1] if states else INITIAL_STATE_SPEC.default      # the last params file wins
            assert effective == "inactive", (node["exec"], states)
    [activation] = [n for n in nodes if n["exec"] == "mobmanip_activate"]
    if path.name == "robot.launch.yaml":
        assert activation["if"] == "$(var activate)" and args["activate"] == "false"
    else:
        started = [n["exec"] for n in nodes if n["exec"] in MANAGED_NODES]
        assert activation["args"].split() == [n for n in MANAGED_NODES if n in started]


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
@pytest.mark.parametrize("namespace", ["", "/robot1"])
def test_robot_state_publisher_gets_all_ten_joints(path: Path, namespace: str) -> None:
    """joint_state_publisher merges the topics the arm's and the wheels' joints are published on, and its
    output (not one of its sources) is what robot_state_publisher reads: all ten joints of the URDF."""
    acts = actions(path)
    args = {**{body["name"]: str(body.get("default", "")) for kind, body in acts if kind == "arg"},
            "namespace": namespace}
    nodes = {body["exec"]: body for kind, body in acts if kind == "node"}
    merger, publisher = nodes["joint_state_publisher"], nodes["robot_state_publisher"]
    [sources] = [p["value"] for p in merger["param"] if p.get("name") == "source_list"]
    resolved = [expand(s, args) for s in sources]
    assert resolved == [topics.resolved(topics.JOINT_STATES, namespace), topics.resolved(topics.WHEEL_STATES,
                                                                                         namespace)]
    output = topics.resolved("joint_states", expand(merger["namespace"], args))       # its relative output
    assert output == topics.resolved(topics.ROBOT_JOINT_STATES, namespace) and output not in resolved
    [remap] = [r for r in publisher["remap"] if r["from"] == "joint_states"]
    assert topics.resolved(remap["to"], namespace) == output
    [description] = [r for r in merger["remap"] if r["from"] == "robot_description"]
    assert expand(description["to"], args) == topics.resolved("robot_description", namespace)


def test_the_one_process_composition_is_the_process_stack_but_its_process_only_nodes() -> None:
    from mobmanip_ros.nodes.sim import STACK as COMPOSED
    from mobmanip_ros.ros.launcher import PROCESS_ONLY, STACK
    assert [node.NODE_NAME for node in COMPOSED] == [n for n in STACK if n not in PROCESS_ONLY]


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_the_launch_files_start_the_one_stack_the_launcher_and_sim_start(path: Path) -> None:
    """ros/launcher.py's STACK is the one list of the stack's nodes: the sim launch starts it in its order, each
    with the launcher's params files (its own config, then stack.yaml); the robot launch starts it without
    the fake hardware, each with its own config then the robot's params file."""
    from mobmanip_ros.ros.launcher import NODE_CONFIGS, STACK, STACK_PARAMS
    acts = actions(path)
    args = {body["name"]: str(body.get("default", "")) for kind, body in acts if kind == "arg"}
    nodes = [body for kind, body in acts if kind == "node" and body["pkg"] == "mobmanip_ros"
             and body["exec"] in DECLARED and body["exec"] != "mobmanip_activate"]
    simulated = path.name == "sim.launch.yaml"
    assert [n["exec"] for n in nodes] == [n for n in STACK if simulated or n != "fake_hardware"]
    for node in nodes:
        files = [Path(expand(p["from"], args)).name for p in node.get("param", []) if "from" in p]
        own = [NODE_CONFIGS[node["exec"]]] if node["exec"] in NODE_CONFIGS else []
        assert files == own + (list(STACK_PARAMS) if simulated else ["robot_params.yaml"]), (node["exec"], files)
