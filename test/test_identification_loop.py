"""Record -> identify -> control on the fake hardware (issue 5), and identify's refusals."""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from harness import HOME
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from mobmanip_ros.control.stack import StackOptions, build_control_stack
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.design import HELD_OUT, PERIODS, design_excitation
from mobmanip_ros.core.identification.estimation import base_parameters, full_parameters
from mobmanip_ros.core.identification.excitation import save_excitation
from mobmanip_ros.core.robot_model import FLANGE_FRAME
from mobmanip_ros.experiments.identification import fake_efforts, fake_parameters, record_excitation
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.recording.bag_writer import BagWriter
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.graph import params_from_file
from mobmanip_ros.sim.closed_loop import OfflineLoop, fake_hardware_plant
from mobmanip_ros.tools import excite, identify

ROOT = Path(__file__).resolve().parents[1]
FAR_GOAL = np.array([2.29, 0.13, 0.74])


JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
          "wrist_3_joint")


@pytest.fixture(scope="module")
def excitation(robot_config, arm_dynamics):
    traj, _ = design_excitation(arm_dynamics, base_parameters(arm_dynamics), HOME, robot_config.arm.velocity_limit,
                                candidates=20)
    return traj


def record_offline_excitation(folder, robot_config, traj, plant=None, effort=None, periods=PERIODS) -> None:
    """The excitation tracked smoothly (PID) on the fake hardware's plant, written as ``excite`` writes it: a
    /joint_states bag in ``folder / "bag"`` and the excitation file beside it.

    The same plant, excitation, controller law and reported current as ``excite`` runs over ROS, stepped
    deterministically at the one-process sim's 100 Hz (the real-time run's accuracy depends on the machine's
    load). ``effort`` maps the applied torques to what the drives report (default: exactly them).
    """
    plant = plant or fake_hardware_plant()
    times, positions, torques = record_excitation(robot_config, traj, periods, plant, rate=100.0, delay=0.003,
                                                  physics_step=0.005)
    if effort is not None:
        torques = effort(torques)
    folder.mkdir(parents=True, exist_ok=True)
    save_excitation(str(folder / "excitation.yaml"), traj, 0.0, fake_hardware=fake_parameters(plant))
    writer = BagWriter(folder / "bag")
    writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    for t, q, tau in zip(times, positions, torques, strict=True):
        msg = JointState(name=list(JOINTS), position=list(q), velocity=[0.0] * 6, effort=list(tau))
        stamp = 1000.0 + t
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int(round((stamp % 1) * 1e9))
        writer.write("/joint_states", serialize_message(msg), int(stamp * 1e9))
    writer.close()


@pytest.fixture(scope="module")
def identified(tmp_path_factory, robot_config, excitation):
    out = tmp_path_factory.mktemp("excitation")
    record_offline_excitation(out, robot_config, excitation)
    assert identify.main([str(out / "bag"), "-o", str(out / "params.yaml")]) == 0
    return out


@pytest.mark.live
def test_excite_records_a_bag_identify_accepts(tmp_path, capsys) -> None:
    """The real-time path, as a user runs it: ``excite`` in a process of its own (optimise, play on the fake
    hardware over ROS and CAN, record), then identify."""
    run = subprocess.run([sys.executable, "-m", "mobmanip_ros.tools.excite", "-o", str(tmp_path), "--candidates",
                          "10", "--periods", "3"], env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    code = identify.main([str(tmp_path / "bag"), "-o", str(tmp_path / "params.yaml"), "--held-out", "1"])
    assert code == 0, f"{capsys.readouterr().err[-2000:]}\nexcite's log:\n{run.stderr[-3000:]}"
    assert yaml.safe_load((tmp_path / "params.yaml").read_text())["condition_number"] < 1e4


def test_a_controller_fault_keeps_the_whole_periods_before_it(tmp_path, capsys) -> None:
    # A stall on a busy machine can fault the controller mid-run: the bag is still usable if it holds
    # enough whole periods before the fault for identify (HELD_OUT + 1), and excite says which.
    assert excite._stopped(63.2, 10.0, "position jumped", tmp_path) == 0
    assert "holds 6 whole periods" in capsys.readouterr().err
    assert excite._stopped(HELD_OUT * 10.0 + 5.0, 10.0, "position jumped", tmp_path) == 1
    assert "run again" in capsys.readouterr().err


def test_a_hold_that_resumes_is_noted_and_one_that_lasts_ends_the_run() -> None:
    # excite used to end the run at the first look that found the controller out of tracking, so a hold of a
    # few periods failed it or not by when it looked; identify drops the period such a hold spoils.
    watch = excite.ControllerWatch()
    looks = [(0.0, True), (0.05, False), (0.10, False), (0.35, True), (5.0, True)]
    assert not any(watch.out_for_good(active, "late", t) for t, active in looks)
    assert watch.interruptions == ["late"]
    t0 = 6.0
    assert not watch.out_for_good(False, "fault", t0)
    assert not watch.out_for_good(False, "fault", t0 + excite.RECOVERY_TIME)
    assert watch.out_for_good(False, "fault", t0 + excite.RECOVERY_TIME + excite.WATCH_PERIOD)
    assert watch.interruptions == ["late", "fault"]


def test_the_compositions_pid_plays_the_excitation_where_the_robots_diverges(robot_config, excitation) -> None:
    # excite plays the excitation with the PID in the one-process composition at 100 Hz, whose cycles come up to
    # 20-30 ms apart: sim.yaml's gains must stay stable with 20 ms of latency; the robot's (250 Hz) gains do not.
    latency = 0.02
    section = yaml.safe_load(config_file("sim.yaml").read_text())["/**/hybrid_controller"]["ros__parameters"]
    composition = ControllerSettings.from_parameters({"law": "pid",
                                                      **{f"pid.{k}": v for k, v in section["pid"].items()}})
    peak = {}
    for name, settings in (("composition", composition), ("robot", ControllerSettings("pid"))):
        loop = OfflineLoop(robot_config, build_control_stack(robot_config, settings, StackOptions(rate=100.0)),
                           fake_hardware_plant(), delay=latency, physics_step=0.005)

        def reference(t: float) -> ActuatorReference:
            q, qd, qdd = (x[0] for x in excitation.sample(float(np.clip(t - 1.0, 0.0, excitation.period))))
            return ActuatorReference(np.concatenate([np.zeros(4), q]), np.concatenate([np.zeros(4), qd]),
                                     np.concatenate([np.zeros(4), qdd]))

        positions = loop.track(reference, excitation.period + 2.0)[1]
        peak[name] = float(np.abs(np.diff(positions, axis=0)).max() * 100.0)     # rad/s
    assert peak["composition"] < 2.0 < 5.0 < peak["robot"], peak       # measured 1.5 against 10 rad/s at 20 ms


def true_base(robot_model, arm_dynamics):
    """The fake arm's base parameters, built independently: the payload appended as a pinocchio body."""
    model = robot_model.arm.copy()
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    p = fake_hardware_plant()
    model.appendBodyToJoint(flange.parentJoint, pin.Inertia(p.payload_mass, flange.placement.act(p.payload_com),
                                                            np.zeros((3, 3))), pin.SE3.Identity())
    base = base_parameters(arm_dynamics)
    return base, base.matrix() @ full_parameters(ArmDynamics(model, p.arm_viscous_friction, p.arm_coulomb_friction))


def relative_errors(params_file, robot_model, arm_dynamics):
    """(names, |estimate - truth| / |truth| per base parameter, truth) of an identified parameter file."""
    data = yaml.safe_load(params_file.read_text())
    assert data["condition_number"] < 1e4
    base, truth = true_base(robot_model, arm_dynamics)
    full = np.array(data["inertial_parameters"] + data["viscous_friction"] + data["coulomb_friction"])
    estimate = base.matrix() @ full
    names = np.array(base.names(robot_model.config.arm.joint_names))
    return names, np.abs(estimate - truth) / np.maximum(np.abs(truth), 1e-12), truth


def assert_gravity_terms_recovered(params_file, robot_model, arm_dynamics) -> None:
    # First moments (m c): what gravity makes observable; the payload the nominal model lacks is in them.
    names, relative, truth = relative_errors(params_file, robot_model, arm_dynamics)
    gravity = [i for i, n in enumerate(names) if n.startswith("mc_") and abs(truth[i]) > 0.1]
    assert len(gravity) >= 4
    assert np.all(relative[gravity] < 0.05), dict(zip(names[gravity], relative[gravity], strict=True))


def test_identification_recovers_the_fake_arms_gravity_terms(identified, robot_model, arm_dynamics) -> None:
    assert_gravity_terms_recovered(identified / "params.yaml", robot_model, arm_dynamics)
    _, relative, truth = relative_errors(identified / "params.yaml", robot_model, arm_dynamics)
    assert np.median(relative[np.abs(truth) > 0.05 * np.abs(truth).max()]) < 0.05
    data = yaml.safe_load((identified / "params.yaml").read_text())
    assert sorted(data["nmse_held_out"])[2] < 0.01          # at least four joints predicted to within 1 %
    assert (identified / "params.png").stat().st_size > 10_000 and (identified / "params.md").exists()


SENSING_SCALE = np.array([1.06, 0.95, 1.04, 0.93, 1.05, 0.97])
SENSING_OFFSET = np.array([0.8, -0.6, 0.5, 0.1, -0.15, 0.1])


def test_eq38_calibrated_from_a_known_payload(tmp_path, robot_config, robot_model, arm_dynamics, robot_layout,
                                               excitation) -> None:
    # Drives whose true K_id, B_id differ from drives.yaml report current I = (tau - B_true) / K_true, which
    # the stack turns into effort with drives.yaml's values; a second run carries a known 2 kg mass.
    arm = robot_layout.on_bus("arm")
    configured = np.array([d.torque_constant for d in arm])
    true_k, true_b = configured * SENSING_SCALE, SENSING_OFFSET
    rng = np.random.default_rng(3)

    def reported(tau):
        current = (tau - true_b) / true_k + rng.normal(0.0, 0.01, tau.shape)     # 10 mA of sensor noise
        return configured * current

    mass, com = 2.0, np.array([0.08, 0.0, 0.05])
    record_offline_excitation(tmp_path, robot_config, excitation, effort=reported, periods=1)
    record_offline_excitation(tmp_path / "payload", robot_config, excitation, effort=reported, periods=1,
                              plant=dataclasses.replace(fake_hardware_plant(), calibration_mass=mass,
                                                        calibration_com=com))
    assert identify.main([str(tmp_path / "bag"), "-o", str(tmp_path / "p.yaml"), "--payload-bag",
                          str(tmp_path / "payload" / "bag"), "--payload-mass", str(mass), "--payload-com",
                          *map(str, com), "--time-split"]) == 0
    calibrated = load_drive_layout(tmp_path / "p_drives.yaml", robot_config.actuator_names).on_bus("arm")
    k = np.array([d.torque_constant for d in calibrated])
    b = np.array([d.torque_offset for d in calibrated])
    used = k != configured
    assert used.sum() >= 4, k                       # the rest are reported too uncertain and keep drives.yaml's
    np.testing.assert_allclose(k[used], true_k[used], rtol=0.01)
    # The offsets are as good as the reported uncertainty says (B_2 competes with gravity on the shoulder).
    report = yaml.safe_load((tmp_path / "p.yaml").read_text())["eq38_calibration"]
    assert report["used"] == used.tolist()
    assert np.all(np.abs(b[used] - true_b[used]) < 3.0 * np.array(report["torque_offset_std"])[used] + 0.02)
    # With the calibration the gravity terms come back; without it, the same bag gives them scaled by the
    # K_id errors, and the base parameters overall are further off.
    assert_gravity_terms_recovered(tmp_path / "p.yaml", robot_model, arm_dynamics)
    assert identify.main([str(tmp_path / "bag"), "-o", str(tmp_path / "raw.yaml"), "--time-split"]) == 0
    with pytest.raises(AssertionError):
        assert_gravity_terms_recovered(tmp_path / "raw.yaml", robot_model, arm_dynamics)
    _, calibrated_error, truth = relative_errors(tmp_path / "p.yaml", robot_model, arm_dynamics)
    _, raw_error, _ = relative_errors(tmp_path / "raw.yaml", robot_model, arm_dynamics)
    significant = np.abs(truth) > 0.05 * np.abs(truth).max()
    print("median relative error of significant base parameters: calibrated",
          np.median(calibrated_error[significant]), "raw", np.median(raw_error[significant]))
    assert np.median(calibrated_error[significant]) < np.median(raw_error[significant])
    assert "Eq. 38 current calibration" in (tmp_path / "p.md").read_text()


def test_the_fake_drives_efforts_are_predicted_within_5_percent_on_every_joint(tmp_path, robot_config, robot_model,
                                                                             arm_dynamics, excitation) -> None:
    # The README's path offline: the efforts as the fake's drives report them (Eq. 38 a few % off, offsets),
    # eight periods, the last three held out. The report's true values are the fake's own parameters.
    record_offline_excitation(tmp_path, robot_config, excitation, effort=lambda tau: fake_efforts(robot_config, tau))
    assert identify.main([str(tmp_path / "bag"), "-o", str(tmp_path / "params.yaml")]) == 0
    data = yaml.safe_load((tmp_path / "params.yaml").read_text())
    assert data["periods_fitted_held_out"] == [PERIODS - HELD_OUT, HELD_OUT]
    assert max(data["nmse_held_out"]) < 0.05, data["nmse_held_out"]
    # The shoulder pan's Eq. 38 offset (no gravity to hide it): the fake's B_id error through its K_id.
    _, per_node = params_from_file(str(config_file("fake_hardware.yaml")))
    scale, error = (np.array(per_node["fake_hardware"][k][4:]) for k in ("torque_constant_scale",
                                                                         "torque_offset_error"))
    assert data["effort_offset"][0] == pytest.approx(-error[0] / scale[0], abs=3 * data["effort_offset_std"][0])
    # Table 1's layout: link rows, its seven columns; each cell "estimate ± std [true]", the true values those
    # of the fake's arm built as a pinocchio body (``true_base``), not by the report's own code.
    report = (tmp_path / "params.md").read_text()
    assert "| link | I_xx | I_xy | I_xz | I_yz | I_zz | mc_x | mc_y |" in report
    base, truth = true_base(robot_model, arm_dynamics)
    names = base.names(robot_config.arm.joint_names)
    row2 = next(line for line in report.splitlines() if line.startswith("| 2 | "))
    mc_x_2 = row2.split("|")[7]
    assert float(mc_x_2.split("[")[1].rstrip("] ")) == pytest.approx(truth[names.index("mc_x_2")], abs=1e-4)
    assert "lumped" in report and "cannot be compared with these one for one" in report


def test_identified_feedforward_tracks_better_than_nominal(identified, robot_config, arm_dynamics) -> None:
    errors, feedback = {}, {}
    for label, path in (("nominal", ""), ("identified", str(identified / "params.yaml"))):
        stack = build_control_stack(robot_config, ControllerSettings("hybrid"), identified_parameters=path)
        log = OfflineLoop(robot_config, stack, fake_hardware_plant()).run([FAR_GOAL], 20.0).arrays()
        errors[label] = np.sqrt(np.mean(np.sum((log["tcp_true"] - log["tcp_reference"]) ** 2, axis=1)))
        feedback[label] = np.sqrt(np.mean(log["feedback"][:, 4:] ** 2))
    assert errors["identified"] < 0.5 * errors["nominal"], errors
    assert feedback["identified"] < feedback["nominal"], feedback


def write_bag(folder, n: int, moving: bool = True, topic: str = "/joint_states") -> None:
    writer = BagWriter(folder)
    writer.add_topic(topic, "sensor_msgs/msg/JointState")
    names = ["shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
             "wrist_3_joint"]
    for k in range(n):
        t = 0.01 * k
        msg = JointState(name=names, position=list(0.3 * np.sin(t * np.arange(1, 7)) * moving),
                         velocity=[0.0] * 6, effort=[1.0] * 6)
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + int(t), int((t % 1) * 1e9)
        writer.write(topic, serialize_message(msg), int((1000 + t) * 1e9))
    writer.close()


@pytest.mark.parametrize("kind, message", [
    ("wrong topic", "no /joint_states messages"),
    ("few samples", "only"),
    ("static arm", "cond(W)"),
])
def test_identify_refuses_bad_bags_with_the_reason(tmp_path, capsys, kind, message) -> None:
    folder = tmp_path / "bag"
    write_bag(folder, 2000 if kind != "few samples" else 50, moving=kind != "static arm",
              topic="/other" if kind == "wrong topic" else "/joint_states")
    assert identify.main([str(folder), "-o", str(tmp_path / "p.yaml")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "p.yaml").exists()
