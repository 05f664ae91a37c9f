"""``ros2 run mobmanip_ros identify <bag> -o params.yaml``: identify the arm's dynamic parameters (§4.1).

Reads /joint_states (positions and efforts, the effort being the drives' current through Eq. 38),
resamples it uniformly, differentiates it (Savitzky-Golay), builds the base regressor (Eq. 31-32,
pinocchio, with friction), solves OLS and WLS on the first 70 % and checks the rest. Writes the
parameter file the hybrid controller loads (``identified_parameters``), a Markdown report (the base
parameters like the paper's Table 1, cond(W), NMSE per joint) and a PNG of measured vs predicted
torque per joint (like Fig. 4).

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
from mobmanip_ros.core.identification.pipeline import (
    IdentificationError,
    IdentificationResult,
    calibrate_currents,
    identify,
)
from mobmanip_ros.core.identified_model import save_identified_arm
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.robot_model import RobotModel
from mobmanip_ros.hardware.drives import DriveLayout, load_drive_layout
from mobmanip_ros.recording.bag_reader import BagContentError, read_joint_states, resample_uniform
from mobmanip_ros.resources import config_file


def report(result: IdentificationResult, joint_names: tuple[str, ...], bag: str) -> str:
    names = result.base.names(joint_names)
    lines = [f"# Identified base parameters from `{bag}`", "",
             f"cond(W) = {result.wls.condition_number:.1f}, {result.base.rank} base parameters "
             f"(of {result.base.n_full}), torque-to-position shift {result.torque_shift:+.2f} samples, "
             "training residual std per joint (N m): "
             + ", ".join(f"{s:.3f}" for s in result.wls.residual_std), "",
             "| joint | NMSE train | NMSE held-out |", "|---|---|---|"]
    lines += [f"| {j} | {a:.4f} | {b:.4f} |" for j, a, b in zip(joint_names, result.nmse_train, result.nmse_test,
                                                               strict=True)]
    lines += ["", "| base parameter | OLS | WLS |", "|---|---|---|"]
    lines += [f"| {n} | {a:.5f} | {b:.5f} |" for n, a, b in zip(names, result.ols.parameters,
                                                              result.wls.parameters, strict=True)]
    return "\n".join(lines) + "\n"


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


def read_run(bag: str, topic: str, joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(time, positions, efforts) of a bag, resampled to a uniform grid."""
    stamps, position, effort = read_joint_states(bag, topic, joints)
    time, position, effort = resample_uniform(stamps, position, effort)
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
    nominal = ArmDynamics(RobotModel.from_config(robot).arm)
    layout = load_drive_layout(args.drives_config or config_file("drives.yaml"), robot.actuator_names)
    calibrated = None
    try:
        time, position, effort = read_run(args.bag, args.topic, joints)
        if args.payload_bag:
            calibrated = _calibrate(args, layout, joints, nominal, (time, position, effort))
            effort = eq38(calibrated[0], joints, eq38(layout, joints, effort, inverse=True))
        result = identify(time, position, effort, nominal, max_condition=args.max_condition)
    except (BagContentError, IdentificationError) as exc:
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
    save_identified_arm(out, joints, result.full[:66], result.full[66:72], result.full[72:],
                        source_bag=str(args.bag), condition_number=result.wls.condition_number,
                        torque_shift_samples=result.torque_shift,
                        nmse_held_out=[float(x) for x in result.nmse_test], **extra)
    text = report(result, joints, args.bag)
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
