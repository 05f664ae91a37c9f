"""``ros2 run mobmanip_ros mobmanip_identify <bag> -o params.yaml``: identify the arm's dynamic parameters (§4.1).

Reads /joint_states (positions and efforts, the effort being the drives' current through Eq. 38) and the
excitation ``excite`` played (``--excitation``, default: ``excitation.yaml`` beside the bag). It cuts the run
into whole periods, averages the first ones and fits them, and predicts the average of the last
``--held-out`` (``core/identification/pipeline.py`` says why); without an excitation file it fits the first
70 % of the run and checks the rest. Positions are differentiated (Savitzky-Golay), the base regressor
(Eq. 31-32, pinocchio, with friction and Eq. 38 offsets) solved by OLS and WLS. Writes the parameter file
the hybrid controller loads (``identified_parameters``), a Markdown report (the 36 rigid-body base
parameters in Table 1's layout, then rotor inertias, friction and offsets, each with its standard
deviation and, for a run on the fake hardware, the fake's true value; cond(W); NMSE per joint) and a PNG
of measured vs predicted torque per joint (like Fig. 4).

Eq. 38 calibration: the efforts in the bags are drive currents converted with drives.yaml's K_id and
B_id. If those are not trusted, record a second run with a known mass at the flange and pass
``--payload-bag``, ``--payload-mass`` and ``--payload-com``: the currents are recovered from the efforts,
K_id and B_id are identified from both runs (``core/identification/current_calibration``), joints whose
K_id is known to within ``--reliable-std`` use the new values, and a calibrated drives file is written.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import yaml

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.current_calibration import DriveCalibration
from mobmanip_ros.core.identification.design import HELD_OUT
from mobmanip_ros.core.identification.excitation import load_excitation
from mobmanip_ros.core.identification.pipeline import (
    IdentificationError,
    IdentificationResult,
    calibrate_currents,
    identify,
)
from mobmanip_ros.core.identified_model import save_identified_arm
from mobmanip_ros.core.models import nominal_arm
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.experiments.identification_report import fake_truth, report, true_model_nmse
from mobmanip_ros.hardware.drives import DriveLayout, load_drive_layout
from mobmanip_ros.recording.bag_reader import BagContentError, read_joint_states, resample_uniform
from mobmanip_ros.resources import config_file


def calibration_report(calibration: DriveCalibration, layout: DriveLayout, used: np.ndarray,
                       joint_names: tuple[str, ...]) -> str:
    arm = {d.joint: d for d in layout.drives}
    lines = ["", "## Eq. 38 current calibration (known payload)", "",
             "| joint | K_id configured | K_id identified | B_id configured | B_id identified | used |",
             "|---|---|---|---|---|---|"]
    for j, name in enumerate(joint_names):
        lines.append(f"| {name} | {arm[name].torque_constant:.4f} | {calibration.torque_constant[j]:.4f} ± "
                     f"{calibration.torque_constant_std[j]:.4f} | {arm[name].torque_offset:.3f} | "
                     f"{calibration.torque_offset[j]:.3f} ± {calibration.torque_offset_std[j]:.3f} | "
                     f"{'yes' if used[j] else 'no: too uncertain'} |")
    return "\n".join(lines) + "\n"


def plot(result: IdentificationResult, joint_names: tuple[str, ...], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    t = result.time_test - result.time_test[0]
    for j, ax in enumerate(axes.flat):
        ax.plot(t, result.measured_test[:, j], label="measured (current, Eq. 38)", color="tab:blue")
        ax.plot(t, result.predicted_test[:, j], "--", label="identified model", color="tab:red")
        ax.set_title(f"{joint_names[j]}  NMSE {result.nmse_test[j]:.4f}", fontsize=9)
        ax.set_ylabel("N m")
    axes[-1, 0].set_xlabel("held-out time (s)")
    axes[-1, 1].set_xlabel("held-out time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def read_run(bag: str, topic: str, joints: tuple[str, ...], uniform: bool = True
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time, positions, efforts) of a bag, resampled to a uniform grid, or as stamped (repeated stamps dropped):
    the periods' own resampling then sees where the recording has gaps."""
    stamps, position, effort = read_joint_states(bag, topic, joints)
    if uniform:
        time, position, effort = resample_uniform(stamps, position, effort)
    else:
        keep = np.concatenate([[True], np.diff(stamps) > 0])
        time, position, effort = stamps[keep], position[keep], effort[keep]
    print(f"identify: {bag}: {len(time)} samples at {1 / np.median(np.diff(time)):.0f} Hz over "
          f"{time[-1] - time[0]:.1f} s", file=sys.stderr)
    return time, position, effort


def eq38(layout: DriveLayout, joints: tuple[str, ...], values: np.ndarray, inverse: bool = False) -> np.ndarray:
    """Currents (A) to joint torques (N m) by each drive's Eq. 38, or back with ``inverse``."""
    drives = {d.joint: d for d in layout.drives}
    convert = [drives[n].current_from_torque if inverse else drives[n].torque_from_current for n in joints]
    return np.column_stack([f(values[:, j]) for j, f in enumerate(convert)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", help="bag folder")
    parser.add_argument("-o", "--output", default="identified_arm.yaml", help="parameter file to write")
    parser.add_argument("--topic", default="/joint_states")
    parser.add_argument("--robot-config", default=None)
    parser.add_argument("--max-condition", type=float, default=1e4)
    parser.add_argument("--excitation", default=None,
                        help="the excitation file the run played (default: excitation.yaml beside the bag)")
    parser.add_argument("--held-out", type=int, default=HELD_OUT, help="whole periods held out for the NMSE")
    parser.add_argument("--time-split", action="store_true",
                        help="fit the first 70 %% of the run and hold the rest out, ignoring the excitation file "
                             "(a run of one period)")
    parser.add_argument("--payload-bag", default=None, help="a run with a known payload: calibrate Eq. 38")
    parser.add_argument("--payload-mass", type=float, default=0.0, help="the known payload (kg)")
    parser.add_argument("--payload-com", type=float, nargs=3, default=[0.08, 0.0, 0.05],
                        help="its centre of mass in the flange frame (m)")
    parser.add_argument("--drives-config", default=None, help="drives.yaml the efforts were converted with")
    parser.add_argument("--reliable-std", type=float, default=0.02,
                        help="use an identified K_id only if its relative standard deviation is below this")
    args = parser.parse_args(argv)
    robot = load_robot_config(args.robot_config or config_file("robot.yaml"))
    joints = robot.arm.joint_names
    nominal = nominal_arm(robot)
    layout = load_drive_layout(args.drives_config or config_file("drives.yaml"), robot.actuator_names)
    excitation_file = Path(args.excitation) if args.excitation else Path(args.bag).parent / "excitation.yaml"
    excitation, fake = None, None
    if not args.time_split and (args.excitation or excitation_file.exists()):
        excitation = load_excitation(str(excitation_file))
        fake = yaml.safe_load(excitation_file.read_text()).get("fake_hardware")
        print(f"identify: whole periods of {excitation_file}", file=sys.stderr)
    calibrated = None
    try:
        time, position, effort = read_run(args.bag, args.topic, joints, uniform=excitation is None)
        if args.payload_bag:
            calibrated = _calibrate(args, layout, joints, nominal, read_run(args.bag, args.topic, joints))
            effort = eq38(calibrated[0], joints, eq38(layout, joints, effort, inverse=True))
        result = identify(time, position, effort, nominal, excitation=excitation, held_out=args.held_out,
                          max_condition=args.max_condition)
    except (BagContentError, IdentificationError, OSError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    out = Path(args.output)
    extra = {}
    if calibrated:
        c = calibrated[1]
        extra["eq38_calibration"] = {
            "payload_bag": str(args.payload_bag), "payload_mass": args.payload_mass, "used": calibrated[2].tolist(),
            **{key: getattr(c, key).tolist() for key in ("torque_constant", "torque_constant_std", "torque_offset",
                                                          "torque_offset_std")}}
    offset, offset_std = result.offsets
    save_identified_arm(out, joints, result.full[:66], result.full[66:72], result.full[72:],
                        source_bag=str(args.bag), condition_number=result.condition_number,
                        torque_shift_samples=result.torque_shift, periods_fitted_held_out=list(result.periods),
                        nmse_held_out=[float(x) for x in result.nmse_test],
                        effort_offset=[float(x) for x in offset],
                        effort_offset_std=[None if np.isnan(x) else float(x) for x in offset_std], **extra)
    truth = truth_nmse = None
    if fake is not None and not calibrated:
        truth = fake_truth(nominal, fake, layout, joints)
        truth_nmse = true_model_nmse(result, nominal, truth)
    text = report(result, joints, args.bag, truth, truth_nmse)
    written = [out, out.with_suffix(".md"), out.with_suffix(".png")]
    if calibrated:
        layout_new, calibration, used = calibrated
        text += calibration_report(calibration, layout, used, joints)
        drives_out = out.with_name(out.stem + "_drives.yaml")
        drives_out.write_text("# drives.yaml with Eq. 38 calibrated by identify from " + str(args.payload_bag)
                              + "\n" + yaml.safe_dump(layout_new.to_dict(), sort_keys=False))
        written.append(drives_out)
    out.with_suffix(".md").write_text(text)
    plot(result, joints, out.with_suffix(".png"))
    print(text)
    print("wrote " + ", ".join(map(str, written)), file=sys.stderr)
    return 0


def _calibrate(args: argparse.Namespace, layout: DriveLayout, joints: tuple[str, ...], nominal: ArmDynamics,
               run: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[DriveLayout, DriveCalibration, np.ndarray]:
    """Eq. 38 from the two runs; the joints known well enough get the identified K_id, B_id."""
    configured = {d.joint: d for d in layout.drives}

    def currents(r):
        return r[0], r[1], eq38(layout, joints, r[2], inverse=True)

    calibration = calibrate_currents(currents(run), currents(read_run(args.payload_bag, args.topic, joints)),
                                     args.payload_mass, np.array(args.payload_com), nominal,
                                     max_condition=args.max_condition)
    used = calibration.reliable(args.reliable_std)
    constants = np.where(used, calibration.torque_constant, [configured[n].torque_constant for n in joints])
    offsets = np.where(used, calibration.torque_offset, [configured[n].torque_offset for n in joints])
    for name in np.array(joints)[~used]:
        print(f"identify: {name}: K_id too uncertain from these runs, keeping drives.yaml's", file=sys.stderr)
    return layout.with_torque_calibration(joints, constants, offsets), calibration, used


if __name__ == "__main__":
    sys.exit(main())
