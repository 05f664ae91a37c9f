"""Record -> identify -> control on the fake hardware (issue 5), and identify's refusals."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import yaml
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.estimation import base_parameters, full_parameters, stacked_regressor
from mobmanip_ros.core.identification.excitation import optimise_excitation
from mobmanip_ros.core.identified_model import load_identified_arm
from mobmanip_ros.core.robot_model import FLANGE_FRAME
from mobmanip_ros.recording.bag_writer import BagWriter
from mobmanip_ros.sim.closed_loop import HOME, OfflineLoop, fake_hardware_plant, make_controller
from mobmanip_ros.tools import excite, identify

FAR_GOAL = np.array([2.29, 0.13, 0.74])


JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
          "wrist_3_joint")


def record_offline_excitation(folder, robot_config, arm_dynamics) -> None:
    """The excitation tracked smoothly (PID) on the fake hardware's plant, written as a /joint_states bag.

    The same plant, excitation, controller law and reported current as ``excite`` runs over ROS, stepped
    deterministically (the real-time run's accuracy depends on the machine's load: see the issue notes).
    """
    base = base_parameters(arm_dynamics)
    grid = np.linspace(0, 10, 60)
    traj, _ = optimise_excitation(lambda tr: np.linalg.cond(base.reduce(stacked_regressor(arm_dynamics,
                                                                                           *tr.sample(grid)))),
                                  6, HOME, excite.RANGE, 0.5 * robot_config.arm.velocity_limit, excite.ACCELERATION,
                                  candidates=20)
    controller, _ = make_controller("pid", robot_config)
    loop = OfflineLoop(robot_config, controller, fake_hardware_plant(), rate=100.0, delay=0.003)

    def reference(t):
        q, qd, qdd = (x[0] for x in traj.sample(min(t, traj.period)))
        return ActuatorReference(np.concatenate([np.zeros(4), q]), np.concatenate([np.zeros(4), qd]),
                                 np.concatenate([np.zeros(4), qdd]))

    times, positions, torques = loop.track(reference, traj.period)
    writer = BagWriter(folder)
    writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    for t, q, tau in zip(times, positions, torques, strict=True):
        msg = JointState(name=list(JOINTS), position=list(q), velocity=[0.0] * 6, effort=list(tau))
        stamp = 1000.0 + t
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(stamp), int(round((stamp % 1) * 1e9))
        writer.write("/joint_states", serialize_message(msg), int(stamp * 1e9))
    writer.close()


@pytest.fixture(scope="module")
def identified(tmp_path_factory, robot_config, arm_dynamics):
    out = tmp_path_factory.mktemp("excitation")
    record_offline_excitation(out / "bag", robot_config, arm_dynamics)
    assert identify.main([str(out / "bag"), "-o", str(out / "params.yaml")]) == 0
    return out


def test_excite_records_a_bag_identify_accepts(tmp_path) -> None:
    # The real-time path: optimise, play on the fake hardware over ROS and CAN, record, identify.
    assert excite.main(["-o", str(tmp_path), "--candidates", "10"]) == 0
    assert identify.main([str(tmp_path / "bag"), "-o", str(tmp_path / "params.yaml")]) == 0
    assert yaml.safe_load((tmp_path / "params.yaml").read_text())["condition_number"] < 1e4


def true_base(robot_model, arm_dynamics):
    model = robot_model.arm.copy()
    flange = model.frames[model.getFrameId(FLANGE_FRAME)]
    p = fake_hardware_plant()
    model.appendBodyToJoint(flange.parentJoint, pin.Inertia(p.payload_mass, flange.placement.act(p.payload_com),
                                                            np.zeros((3, 3))), pin.SE3.Identity())
    base = base_parameters(arm_dynamics)
    return base, base.matrix() @ full_parameters(ArmDynamics(model, p.arm_viscous_friction, p.arm_coulomb_friction))


def test_identification_recovers_the_fake_arms_gravity_terms(identified, robot_model, arm_dynamics) -> None:
    data = yaml.safe_load((identified / "params.yaml").read_text())
    assert data["condition_number"] < 1e4
    base, truth = true_base(robot_model, arm_dynamics)
    full = np.array(data["inertial_parameters"] + data["viscous_friction"] + data["coulomb_friction"])
    estimate = base.matrix() @ full
    names = base.names(robot_model.config.arm.joint_names)
    # First moments (m c): what gravity makes observable; the payload the nominal model lacks is in them.
    gravity = [i for i, n in enumerate(names) if n.startswith("mc_") and abs(truth[i]) > 0.1]
    relative = np.abs(estimate - truth) / np.maximum(np.abs(truth), 1e-12)
    assert len(gravity) >= 4
    assert np.all(relative[gravity] < 0.05), dict(zip(np.array(names)[gravity], relative[gravity], strict=True))
    significant = np.abs(truth) > 0.05 * np.abs(truth).max()
    assert np.median(relative[significant]) < 0.05
    assert sorted(data["nmse_held_out"])[2] < 0.01          # at least four joints predicted to within 1 %
    assert (identified / "params.png").stat().st_size > 10_000 and (identified / "params.md").exists()


def test_identified_feedforward_tracks_better_than_nominal(identified, robot_config, arm_dynamics) -> None:
    arm = load_identified_arm(identified / "params.yaml", arm_dynamics, robot_config.arm.joint_names)
    errors, feedback = {}, {}
    for label, model in (("nominal", None), ("identified", arm)):
        controller, _ = make_controller("hybrid", robot_config, identified_arm=model)
        log = OfflineLoop(robot_config, controller, fake_hardware_plant()).run([FAR_GOAL], 20.0).arrays()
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
