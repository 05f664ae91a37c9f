"""The §5 experiments' feed-forward model, identified first (§4.1, Fig. 3): excite -> identify, offline.

The excitation ``excite`` would design is tracked by the PID law on the fake hardware's plant at the
experiments' rate and latency, and recorded as the fake's drives report it: the mean torque over each
period, through their Eq. 38 sensing (config/fake_hardware.yaml's K_id and B_id errors), read back with
drives.yaml's. ``identify`` then fits it by whole periods, as it fits a bag.
"""
from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.control.stack import StackOptions, build_control_stack
from mobmanip_ros.core.controller_settings import ControllerSettings
from mobmanip_ros.core.controllers import ActuatorReference
from mobmanip_ros.core.identification.design import HELD_OUT, PERIODS, design_excitation
from mobmanip_ros.core.identification.estimation import base_parameters
from mobmanip_ros.core.identification.excitation import FourierExcitation, save_excitation
from mobmanip_ros.core.identification.pipeline import IdentificationResult, identify
from mobmanip_ros.core.identified_model import save_identified_arm
from mobmanip_ros.core.models import nominal_arm
from mobmanip_ros.core.robot_config import RobotConfig
from mobmanip_ros.experiments.identification_report import fake_truth, report, true_model_nmse
from mobmanip_ros.experiments.scenarios import CONTROL_RATE, LATENCY, PHYSICS_STEP
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.resources import config_file
from mobmanip_ros.sim.closed_loop import OfflineLoop, fake_hardware_plant
from mobmanip_ros.sim.plant import PlantParameters
from mobmanip_ros.sim.true_robot import true_robot

START_DELAY = 1.0
"""s at rest before the excitation, as excitation_player waits."""


def fake_sensing() -> tuple[list[float], list[float]]:
    """The fake arm drives' Eq. 38 errors (K_id scale, B_id error) from config/fake_hardware.yaml."""
    fake = true_robot()
    return list(fake["torque_constant_scale"])[-6:], list(fake["torque_offset_error"])[-6:]


def fake_parameters(plant: PlantParameters) -> dict:
    """The excitation file's ``fake_hardware`` block (what identify compares with) for ``plant``."""
    scale, offset = fake_sensing()
    return {"payload_mass": plant.payload_mass, "payload_com": plant.payload_com.tolist(),
            "calibration_mass": plant.calibration_mass, "calibration_com": plant.calibration_com.tolist(),
            "arm_viscous_friction": plant.arm_viscous_friction.tolist(),
            "arm_coulomb_friction": plant.arm_coulomb_friction.tolist(),
            "torque_constant_scale": scale, "torque_offset_error": offset}


def record_excitation(robot: RobotConfig, traj: FourierExcitation, periods: int, plant: PlantParameters,
                      rate: float = CONTROL_RATE, delay: float = LATENCY, physics_step: float = PHYSICS_STEP
                      ) -> tuple[NDArray, NDArray, NDArray]:
    """(time, arm positions, mean applied arm torque over each period) of ``periods`` periods tracked by PID,
    with rest before and after."""
    stack = build_control_stack(robot, ControllerSettings("pid"), StackOptions(rate=rate))
    loop = OfflineLoop(robot, stack, plant, delay=delay, physics_step=physics_step)
    length = periods * traj.period

    def reference(t: float) -> ActuatorReference:
        q, qd, qdd = (x[0] for x in traj.sample(float(np.clip(t - START_DELAY, 0.0, length))))  # Eq. 33: at rest
        return ActuatorReference(np.concatenate([np.zeros(4), q]), np.concatenate([np.zeros(4), qd]),
                                 np.concatenate([np.zeros(4), qdd]))

    return loop.track(reference, length + 2 * START_DELAY)


def fake_efforts(robot: RobotConfig, torque: NDArray) -> NDArray[np.float64]:
    """The efforts the stack reports for the applied arm torques: each drive's current by its true Eq. 38
    (``fake_sensing``), turned back into torque with drives.yaml's."""
    layout = load_drive_layout(config_file("drives.yaml"), robot.actuator_names)
    by_joint = {d.joint: d for d in layout.drives}
    scale, error = fake_sensing()
    drives = [by_joint[name] for name in robot.arm.joint_names]
    return np.column_stack([
        [d.torque_from_current(d.with_torque_sensing(k, b).current_from_torque(x)) for x in torque[:, j]]
        for j, (d, k, b) in enumerate(zip(drives, scale, error, strict=True))])


def identify_offline(robot: RobotConfig, out: Path, periods: int = PERIODS, seed: int = 0, candidates: int = 40,
                     progress: Callable[[str], None] | None = None) -> tuple[Path, IdentificationResult]:
    """Design, play and identify; writes ``out/identified_arm.yaml`` (and the excitation beside it)."""
    out.mkdir(parents=True, exist_ok=True)
    nominal = nominal_arm(robot)
    base = base_parameters(nominal)
    traj, cond = design_excitation(nominal, base, robot.arm.home_posture, robot.arm.velocity_limit, seed, candidates,
                                   progress)
    plant = fake_hardware_plant()
    save_excitation(str(out / "excitation.yaml"), traj, cond, fake_hardware=fake_parameters(plant))
    if progress:
        progress(f"identification: playing {periods} x {traj.period:.0f} s on the fake hardware's plant")
    time, position, torque = record_excitation(robot, traj, periods, plant)
    result = identify(time, position, fake_efforts(robot, torque), nominal, excitation=traj, held_out=HELD_OUT)
    path = out / "identified_arm.yaml"
    save_identified_arm(path, robot.arm.joint_names, result.full[:66], result.full[66:72], result.full[72:],
                        source_bag="offline excitation on the fake hardware's plant",
                        condition_number=result.condition_number, periods_fitted_held_out=list(result.periods),
                        nmse_held_out=[float(x) for x in result.nmse_test])
    layout = load_drive_layout(config_file("drives.yaml"), robot.actuator_names)
    truth = fake_truth(nominal, fake_parameters(plant), layout, robot.arm.joint_names)
    path.with_suffix(".md").write_text(report(result, robot.arm.joint_names, "the offline excitation", truth,
                                              true_model_nmse(result, nominal, truth)))
    return path, result
