"""The §5 experiments and the PSO tuner, in their short (CI) versions: outputs, physics, repeatability."""
from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest
import yaml
from rosbags.rosbag2 import Reader

from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.identification.current_calibration import payload_parameter_change
from mobmanip_ros.core.identification.estimation import full_parameters
from mobmanip_ros.core.identified_model import save_identified_arm
from mobmanip_ros.nodes.hybrid_controller import SPECS
from mobmanip_ros.ros.parameters import flattened
from mobmanip_ros.sim.closed_loop import fake_hardware_plant
from mobmanip_ros.tools import experiments, tune

SHORT = "0.05"


def run_tool(module, *args: str, expect: int = 0) -> subprocess.CompletedProcess:
    """The tool as a user runs it, in its own process: its worker pool never shares this test process."""
    done = subprocess.run([sys.executable, "-m", module.__name__, *args], capture_output=True, text=True,
                          timeout=600)
    assert done.returncode == expect, done.stderr[-2000:]
    return done


def rows(path):
    with open(path) as f:
        return {r["run"]: r for r in csv.DictReader(f)}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("experiments")
    run_tool(experiments, "-o", str(out), "--short", SHORT, "--quiet", "--bag")
    return out


def test_every_experiment_writes_its_figures_tables_and_bags(short_run) -> None:
    for name, figures in (("slip", ("path", "error", "wheel_torque", "wheel_speed", "arm_torque", "arm_speed")),
                          ("arc", ("path", "error", "wheel_torque", "wheel_speed", "arm_torque", "arm_speed")),
                          ("feedforward", ("path", "error", "torques", "arm_torque", "arm_speed")),
                          ("comparison", ("path", "error", "wheel_torque", "arm_torque"))):
        for figure in figures:
            assert (short_run / f"{name}_{figure}.png").stat().st_size > 20_000, (name, figure)
        assert (short_run / f"{name}.md").read_text().count("\n") >= 3
        assert rows(short_run / f"{name}.csv")
    assert "![comparison_path](comparison_path.png)" in (short_run / "summary.md").read_text()
    # One command: the feed-forward was identified first (excite -> identify on the fake's plant).
    assert "identified first" in (short_run / "summary.md").read_text()
    assert "| link | I_xx |" in (short_run / "identification" / "identified_arm.md").read_text()
    held_out = yaml.safe_load((short_run / "identification" / "identified_arm.yaml").read_text())["nmse_held_out"]
    assert max(held_out) < 0.05, held_out
    # The bags open in a standard reader, with one /joint_states message per control period.
    with Reader(short_run / "comparison_pid_external_bag") as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    duration = float(rows(short_run / "comparison.csv")["PID"]["duration_s"])
    assert counts["/joint_states"] == pytest.approx(duration * 250, abs=1)
    assert set(counts) >= {"/tcp/desired", "/tcp/actual", "/odom", "/effort_feedforward"}


def test_comparison_ranks_the_controllers_as_their_models_predict(short_run) -> None:
    # The same plant, path, latency and noise: the model-based law tracks the arm's reference best, on the
    # model identified first better than on the nominal one, and plain PID, with no gravity model, sags the
    # most in z.
    table = rows(short_run / "comparison.csv")
    joint = {k: float(v["rms_arm_joint_error_mrad"]) for k, v in table.items()}
    assert joint["Hybrid"] < joint["Hybrid, nominal model"] < joint["SMC"] < joint["PID"], joint
    # The robot's own law, on the nominal model as shipped: its surface integral holds the payload the model
    # lacks, which the paper's law on the same model leaves as a standing error (full length: 0.031 against
    # 0.44 mrad).
    assert joint["Hybrid, deployed (config/hybrid_controller.yaml)"] < 0.5 * joint["Hybrid, nominal model"], joint
    z = {k: float(v["max_z_mm"]) for k, v in table.items()}
    assert z["PID"] > 3 * max(z["Hybrid"], z["SMC"]), z
    # Given the model's feed-forward the same PID carries gravity and no longer sags.
    assert z["PID, model feed-forward"] < z["PID"] / 3, z


def test_slip_is_invisible_to_wheel_odometry_but_not_to_an_external_localisation(short_run) -> None:
    # Odometry integrates wheel turns that do not move the platform; an external pose, with the traction
    # estimated from it, keeps the TCP near the path through the windows. (When the grip comes back the
    # fast-spinning wheels lurch the platform forward; that transient is in the overall figure.)
    table = rows(short_run / "slip.csv")
    external, odometry = table["Hybrid, external localisation"], table["Hybrid, wheel odometry only"]
    assert float(external["rms_tcp_in_slip_mm"]) < float(odometry["rms_tcp_in_slip_mm"]) / 5
    assert float(odometry["rms_tcp_mm"]) > 2 * float(external["rms_tcp_mm"])


NOMINAL_FEEDFORWARD = ("feedforward", "--short", SHORT, "--quiet", "--nominal")


@pytest.fixture(scope="module")
def nominal_feedforward(tmp_path_factory):
    """The feedforward experiment on the nominal model, once for the tests that need it."""
    out = tmp_path_factory.mktemp("nominal_feedforward")
    run_tool(experiments, *NOMINAL_FEEDFORWARD, "-o", str(out))
    return out


def test_same_seed_same_numbers(nominal_feedforward, tmp_path) -> None:
    run_tool(experiments, *NOMINAL_FEEDFORWARD, "-o", str(tmp_path))
    assert (nominal_feedforward / "feedforward.csv").read_text() == (tmp_path / "feedforward.csv").read_text()


def test_unknown_experiment_refused(tmp_path) -> None:
    assert "unknown" in run_tool(experiments, "nope", "-o", str(tmp_path), expect=2).stderr


def test_tune_writes_a_params_file_the_controller_node_accepts(tmp_path) -> None:
    run_tool(tune, "smc", "-o", str(tmp_path), "--particles", "3", "--iterations", "1", "--train", "1",
             "--held-out", "1", "--duration", "2")
    nested_data = yaml.safe_load((tmp_path / "tuned_smc.yaml").read_text())["/**/hybrid_controller"]
    data = flattened(nested_data["ros__parameters"])       # the dotted names rcl's parser gives the node
    specs = {s.name: s for s in SPECS}
    for key, value in data.items():             # every key a declared parameter, inside its declared range
        spec = specs[key]
        for v in np.atleast_1d(value) if not isinstance(value, str) else ():
            assert spec.low is None or spec.low <= v <= spec.high, (key, v)
    assert ControllerSettings.from_parameters(data).mode == "smc"
    report = (tmp_path / "tune_smc.md").read_text()
    start, best = (float(x) for x in report.split("Training J: defaults ")[1].split(".\n")[0].split(", tuned "))
    assert best <= start                        # the defaults are a particle: never worse on training
    assert (tmp_path / "tune_smc.png").stat().st_size > 10_000
    candidates = np.genfromtxt(tmp_path / "tune_smc.csv", delimiter=",", names=True)
    assert candidates.dtype.names == tune.CANDIDATE_COLUMNS and len(candidates) == 3 * 2    # particles x (1 + 1)
    assert candidates["J"].min() == pytest.approx(best, rel=1e-3)       # the report's 4 digits
    assert "| RMS TCP (mm) | chattering (N m/s) |" in report


def test_tune_takes_the_pid_with_the_model_and_refuses_a_feedforward_for_another_law(tmp_path) -> None:
    run_tool(tune, "pid", "--feedforward", "-o", str(tmp_path), "--particles", "2", "--iterations", "1",
             "--train", "1", "--held-out", "1", "--duration", "1")
    data = flattened(yaml.safe_load((tmp_path / "tuned_pid.yaml").read_text())["/**/hybrid_controller"]
                     ["ros__parameters"])
    settings = ControllerSettings.from_parameters(data)
    assert settings.mode == "pid" and settings.pid_feedforward
    assert "PSO tuning of pid + feed-forward" in (tmp_path / "tune_pid.md").read_text()
    done = run_tool(tune, "hybrid", "--feedforward", "-o", str(tmp_path), expect=2)
    assert "--feedforward is the PID's" in done.stderr


def test_the_trade_off_front_is_every_candidate_no_other_beats_in_both(rng) -> None:
    """Against the definition, pair by pair: a row is on the front iff no row has both less RMS error and less
    chattering (ties broken towards the first; diverged or early-stopped candidates are on no front)."""
    candidates = tune.Candidates()
    table = np.column_stack([rng.integers(0, 5, 200), rng.random(200), rng.random(200), rng.random(200),
                             rng.random(200), np.ones(200)])
    table[::17, 1:5] = [np.inf, np.nan, np.nan, np.nan]         # diverged
    table[::13, 2:6] = [np.nan, np.nan, np.nan, 0.0]            # stopped early: J is a bound, no metrics
    candidates.rows = [tuple(r) for r in table]
    front = candidates.pareto_front()
    alive = table[np.isfinite(table[:, 2])]
    dominated = [any((o[2] <= r[2] and o[3] <= r[3]) and (o[2] < r[2] or o[3] < r[3]) for o in alive) for r in alive]
    expected = alive[~np.array(dominated)]
    np.testing.assert_array_equal(front, expected[np.argsort(expected[:, 2])])
    assert np.all(np.diff(front[:, 3]) < 0)                 # along the front, less chattering costs more error


def test_feedforward_from_an_identified_file_leaves_less_to_the_feedback(nominal_feedforward, tmp_path, arm_dynamics,
                                                                         robot_config) -> None:
    # The fake arm's own parameters (nominal links + its payload, its friction) as an identified file: the
    # feed-forward then carries what the sliding mode had to supply, so the joints track closer.
    plant = fake_hardware_plant()
    full = full_parameters(arm_dynamics) + payload_parameter_change(arm_dynamics, plant.payload_mass,
                                                                    plant.payload_com)
    save_identified_arm(tmp_path / "true.yaml", robot_config.arm.joint_names, full[:66], plant.arm_viscous_friction,
                        plant.arm_coulomb_friction)
    run_tool(experiments, "feedforward", "-o", str(tmp_path), "--short", SHORT, "--quiet", "--identified",
             str(tmp_path / "true.yaml"))
    error = {label: float(rows(folder / "feedforward.csv")["Hybrid"]["rms_arm_joint_error_mrad"])
             for label, folder in (("nominal", nominal_feedforward), ("identified", tmp_path))}
    assert error["identified"] < 0.8 * error["nominal"], error


def test_each_pid_row_takes_its_own_gains_and_says_itself_whether_it_has_the_model() -> None:
    """A tuned plain PID and a tuned PID + feed-forward given together: each comparison row runs its own file's
    gains, and the feed-forward is the row's, whatever the file said; with no PID + feed-forward file that row
    takes the PID's gains."""
    from dataclasses import replace as changed

    from mobmanip_ros.core.controller_settings import PidGains
    from mobmanip_ros.experiments.configuration import deployed_planner
    from mobmanip_ros.experiments.scenarios import PID_FEEDFORWARD_KEY, cases
    plain = ControllerSettings("pid", pid=PidGains().scaled(2.0, 2.0, 2.0))
    fed = ControllerSettings("pid", pid=PidGains().scaled(3.0, 3.0, 3.0), pid_feedforward=True)
    given = {"pid": changed(plain, pid_feedforward=True), PID_FEEDFORWARD_KEY: fed}
    rows = {c.variant.label: c.settings for c in cases(["comparison"], 0.01, 1, given, deployed_planner(),
                                                        identified=True)}
    assert rows["PID"] == plain and rows["PID, model feed-forward"] == fed
    only_pid = {c.variant.label: c.settings for c in cases(["comparison"], 0.01, 1, {"pid": plain}, deployed_planner(),
                                                            identified=True)}
    assert only_pid["PID, model feed-forward"] == changed(plain, pid_feedforward=True)
