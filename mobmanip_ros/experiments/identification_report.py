"""The ``identify`` report: Table 1's layout for the rigid-body base parameters, then rotors, friction, offsets.

Each value comes with its standard deviation and, for a run on the fake hardware, the fake's true value:
its nominal links plus the payload, its joint friction, and the Eq. 38 offset its drives' sensing puts
into the efforts (the ``fake_hardware`` block ``excite`` writes into the excitation file).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.identification.current_calibration import payload_parameter_change
from mobmanip_ros.core.identification.estimation import PER_LINK, TABLE_1, full_parameters, nmse
from mobmanip_ros.core.identification.pipeline import IdentificationResult
from mobmanip_ros.hardware.drives import DriveLayout


@dataclass(frozen=True)
class FakeTruth:
    """What the fake hardware really had: the full parameter vector (``estimation.full_parameters``' order), and
    how its drives' sensing turns a joint's torque into the effort recorded: effort = gain * torque + offset."""

    full: NDArray[np.float64]
    effort_gain: NDArray[np.float64]
    effort_offset: NDArray[np.float64]


def fake_truth(nominal: ArmDynamics, fake: dict, layout: DriveLayout, joints: tuple[str, ...]) -> FakeTruth:
    """The truth from the fake's parameters (``fake``: its payload, calibration mass, friction and Eq. 38 errors)."""
    n = nominal.n
    full = full_parameters(nominal)
    for mass, com in (("payload_mass", "payload_com"), ("calibration_mass", "calibration_com")):
        if fake.get(mass, 0.0) > 0:
            full = full + payload_parameter_change(nominal, fake[mass], fake[com])
    full[11 * n:12 * n], full[12 * n:] = fake["arm_viscous_friction"], fake["arm_coulomb_friction"]
    drives = {d.joint: d for d in layout.drives}
    effort = []
    for j, name in enumerate(joints):        # Eq. 38 as the drive senses it, read back as drives.yaml configures it
        sensing = drives[name].with_torque_sensing(fake["torque_constant_scale"][j], fake["torque_offset_error"][j])
        effort.append([drives[name].torque_from_current(sensing.current_from_torque(t)) for t in (0.0, 1.0)])
    at_zero, at_one = np.array(effort).T
    return FakeTruth(full, at_one - at_zero, at_zero)


def true_model_nmse(result: IdentificationResult, nominal: ArmDynamics, truth: FakeTruth) -> np.ndarray:
    """Eq. 39 of the fake's own model on the held-out data: what the noise alone costs."""
    true_arm = nominal.with_parameters(truth.full[:66], truth.full[66:72], truth.full[72:])
    # The efforts are the applied torques through the fake's Eq. 38 sensing: measured at zero and at unit torque.
    predicted = np.array([true_arm.inverse_dynamics(q, v, a) + true_arm.friction(v) for q, v, a in zip(
        *result.motion_test, strict=True)])
    return nmse(result.measured_test, predicted * truth.effort_gain + truth.effort_offset)


def _cell(value: float, std: float, truth: float | None) -> str:
    text = f"{value:.4f} ± {std:.4f}"
    return text if truth is None else f"{text} [{truth:.4f}]"


def _split_name(name: str) -> tuple[str, int]:
    kind, index = name.rsplit("_", 1)
    return kind, int(index)


def report(result: IdentificationResult, joint_names: tuple[str, ...], bag: str, truth: FakeTruth | None = None,
           truth_nmse: NDArray | None = None) -> str:
    """The Markdown report (``truth_nmse``: the fake's true model's NMSE on the same held-out data)."""
    base, wls = result.base, result.wls
    names = base.names(joint_names)
    true_base = None if truth is None else base.matrix() @ truth.full
    fitted, held = result.periods
    split = (f"{fitted + held} whole periods of the excitation: {fitted} averaged and fitted, {held} averaged and "
             f"held out ({result.dropped_periods} dropped)" if fitted else "a time split of one run")
    lines = [f"# Identified base parameters from `{bag}`", "",
             f"{split}; cond(W) = {result.condition_number:.1f}; {base.rank} base parameters of {base.n_full}; "
             f"torque-to-position shift {result.torque_shift:+.2f} samples; residual std per joint (N m): "
             + ", ".join(f"{s:.3f}" for s in wls.residual_std) + ".", ""]
    head = "| joint | NMSE fitted | NMSE held-out |" + (" held-out NMSE of the fake's true model |" if
                                                         truth_nmse is not None else "")
    lines += [head, "|---" * (head.count("|") - 1) + "|"]
    for j, name in enumerate(joint_names):
        extra = f" {truth_nmse[j]:.4f} |" if truth_nmse is not None else ""
        lines.append(f"| {name} | {result.nmse_train[j]:.4f} | {result.nmse_test[j]:.4f} |{extra}")
    std = wls.std[:base.rank]
    value = wls.parameters[:base.rank]
    at = {name: k for k, name in enumerate(names)}

    def cell(name: str) -> str:
        k = at.get(name)
        return "" if k is None else _cell(value[k], std[k], None if true_base is None else true_base[k])

    rigid = [nm for nm in names if _split_name(nm)[0] in PER_LINK]
    gain_note = []
    if truth is not None and np.max(np.abs(truth.effort_gain - 1.0)) > 1e-3:
        gain_note = ["", "The efforts came through drives.yaml's Eq. 38 while the fake's drives sense torque with "
                     "gains " + ", ".join(f"{g:.3f}" for g in truth.effort_gain) + " per joint: each joint's row "
                     "of the dynamics is seen scaled by its gain, which no parameter set undoes, so estimates "
                     "that several joints share are off by a few % more than their standard deviations "
                     "(calibrate with --payload-bag)."]
    lines += gain_note
    lines += ["", f"## Rigid-body base parameters ({len(rigid)}; the paper's Table 1 layout)", "",
              "Estimate ± one standard deviation" + (" [the fake's true value]" if truth else "") + "; I in kg m², "
              "mc in kg m, about each joint frame's origin, with the parameters they absorb (Eq. 32). Table 1's "
              "numbers belong to the authors' robot, in its frames, so they cannot be compared with these one for "
              "one.", "", "| link | " + " | ".join(TABLE_1) + " |", "|---" * (len(TABLE_1) + 1) + "|"]
    for link in range(1, len(joint_names) + 1):
        lines.append(f"| {link} | " + " | ".join(cell(f"{p}_{link}") for p in TABLE_1) + " |")
    other = [nm for nm in rigid if _split_name(nm)[0] not in TABLE_1]
    if other:
        lines += ["", "Outside Table 1's columns: " + "; ".join(f"{nm} {cell(nm)}" for nm in other)]
    offset, offset_std = result.offsets
    lines += ["", "## Rotor inertias, friction and Eq. 38 offsets", "",
              "Ia in kg m², Fv in N m s/rad, Fc in N m; the offset is the constant the efforts are off by (N m: not "
              "part of the model). A blank rotor inertia is lumped into the link columns (Ia_1 into I_zz_1); an "
              "offset too collinear with the dynamics to tell apart (variance inflation above 100) is left at 0.", "",
              "| joint | Ia | Fv | Fc | Eq. 38 offset |", "|---|---|---|---|---|"]
    for j, jname in enumerate(joint_names, start=1):
        cells = [cell(f"{kind}_{j}") for kind in ("Ia", "Fv", "Fc")]
        o_truth = None if truth is None else truth.effort_offset[j - 1]
        cells.append("not identified" + ("" if o_truth is None else f" [{o_truth:.4f}]") if np.isnan(offset_std[j - 1])
                     else _cell(offset[j - 1], offset_std[j - 1], o_truth))
        lines.append(f"| {jname} | " + " | ".join(cells) + " |")
    lines += ["", "## Every base parameter", "", "| base parameter | OLS | WLS | std |" + (" true |" if truth else ""),
              "|---|---|---|---|" + ("---|" if truth else "")]
    for k, nm in enumerate(names):
        tail = f" {true_base[k]:.5f} |" if true_base is not None else ""
        lines.append(f"| {nm} | {result.ols.parameters[k]:.5f} | {value[k]:.5f} | {std[k]:.5f} |{tail}")
    return "\n".join(lines) + "\n"
