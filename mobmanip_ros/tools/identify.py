"""``ros2 run mobmanip_ros identify <bag> -o params.yaml``: identify the arm's dynamic parameters (§4.1).

Reads /joint_states (positions and efforts, the effort being the drives' current through Eq. 38),
resamples it uniformly, differentiates it (Savitzky-Golay), builds the base regressor (Eq. 31-32,
pinocchio, with friction), solves OLS and WLS on the first 70 % and checks the rest. Writes the
parameter file the hybrid controller loads (``identified_parameters``), a Markdown report (the base
parameters like the paper's Table 1, cond(W), NMSE per joint) and a PNG of measured vs predicted
torque per joint (like Fig. 4).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.pipeline import IdentificationError, IdentificationResult, identify
from mobmanip_ros.core.identified_model import save_identified_arm
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.robot_model import RobotModel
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("bag", help="bag folder")
    parser.add_argument("-o", "--output", default="identified_arm.yaml", help="parameter file to write")
    parser.add_argument("--topic", default="/joint_states")
    parser.add_argument("--robot-config", default=None)
    parser.add_argument("--max-condition", type=float, default=1e4)
    args = parser.parse_args(argv)
    robot = load_robot_config(args.robot_config or config_file("robot.yaml"))
    nominal = ArmDynamics(RobotModel.from_config(robot).arm)
    try:
        stamps, position, effort = read_joint_states(args.bag, args.topic, robot.arm.joint_names)
        time, position, effort = resample_uniform(stamps, position, effort)
        print(f"identify: {len(time)} samples at {1 / np.median(np.diff(time)):.0f} Hz over "
              f"{time[-1] - time[0]:.1f} s", file=sys.stderr)
        result = identify(time, position, effort, nominal, max_condition=args.max_condition)
    except (BagContentError, IdentificationError) as exc:
        print(f"identify: {exc}", file=sys.stderr)
        return 2
    out = Path(args.output)
    save_identified_arm(out, robot.arm.joint_names, result.full[:66], result.full[66:72], result.full[72:],
                        source_bag=str(args.bag), condition_number=result.wls.condition_number,
                        torque_shift_samples=result.torque_shift,
                        nmse_held_out=[float(x) for x in result.nmse_test])
    text = report(result, robot.arm.joint_names, args.bag)
    out.with_suffix(".md").write_text(text)
    plot(result, robot.arm.joint_names, out.with_suffix(".png"))
    print(text)
    print(f"wrote {out}, {out.with_suffix('.md')}, {out.with_suffix('.png')}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
