"""Issue 11 item 4: the lean real-time path computes what the straightforward one computed.

``test/data/hot_path_reference.npz`` holds inputs drawn here (seeded) and the outputs the implementation
before the hot-path work (commit ed3124b) gave for them: the planner step (Eq. 19-28) over 48 scenarios of
10 periods each (far and near goals, given platform goals, moving goals, no goal, goals already held,
measured and unmeasured, traction down to 0.2, near-singular arms, the motion-time criterion, psi anywhere),
and the Hybrid (nominal and identified feed-forward), SMC and PID laws (Eq. 41-44) on 300 states with
errors from 0 through the boundary of phi's linear part to 0.5 rad. The replay must match to 1e-9 (absolute
and relative); the acceleration as what it changes the velocity by in its period (it is that change / dt).
For scale: moving the frozen implementation's own inputs by one ulp moves its velocities by up to 1.4e-10
rad/s (near-singular arms), its accelerations by 3.5e-8 rad/s^2.

The planner's outputs were frozen again, on purpose, when issue 21 changed what it computes (items 1-3: under
slip the tasks are solved with the unscaled Jacobian and the wheel rates divided by the traction; the TCP's speed
limit bounds the arm's own share of the TCP velocity; the criteria start from the reading and the motion time
restarts when D_TCP-M is met). Those changes are tested from first principles in test_arbitration and
test_criteria; this file guards the lean path against any later change that is not on purpose.

Regenerate only on purpose, from the implementation to freeze: ``python test/test_hot_path_equivalence.py --write``
(everything) or ``--write-planner`` (the planner's inputs and outputs only, the laws' kept).
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from harness import HOME

from mobmanip_ros.core.arbitration import GoalRejected, PlannerParameters, WholeBodyPlanner
from mobmanip_ros.core.controller_settings import ControllerSettings, build_controller
from mobmanip_ros.core.controllers import ActuatorReference, ActuatorState
from mobmanip_ros.core.criteria import SwitchingParameters
from mobmanip_ros.core.dynamics import ArmDynamics
from mobmanip_ros.core.kinematics import WholeBodyKinematics
from mobmanip_ros.core.mecanum import MecanumKinematics
from mobmanip_ros.core.models import combined_dynamics
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.core.robot_model import RobotModel
from mobmanip_ros.core.trajectories import TrajectorySample
from mobmanip_ros.resources import config_file

REFERENCE = Path(__file__).parent / "data" / "hot_path_reference.npz"
SCENARIOS, PERIODS, LAW_CASES = 48, 10, 300
POSTURE = HOME
STATUS_FLOATS = ("psi", "mu", "tcp_error", "orientation_error", "base_error", "tcp_distance", "platform_distance",
                 "primary_residual_1", "primary_residual_2")
GOAL_KINDS = ("none", "set", "set_with_base", "track", "hold")
TOLERANCE = {"rtol": 1e-9, "atol": 1e-9}


def robot():
    return load_robot_config(config_file("robot.yaml"))


def make_planner(cfg, max_tcp_time: float = 20.0, mu_max: float = 400.0) -> WholeBodyPlanner:
    p = cfg.platform
    kinematics = WholeBodyKinematics(RobotModel.from_config(cfg), MecanumKinematics(p.wheel_radius, p.half_wheelbase,
                                                                                      p.half_track))
    limits = np.concatenate([np.full(4, p.wheel_velocity_limit), cfg.arm.velocity_limit])
    # Frozen under exact priority, the default then; the paper's form is checked against the printed formulas
    # in test_nullspace.
    params = PlannerParameters(switching=SwitchingParameters(max_tcp_time=max_tcp_time, mu_max=mu_max,
                                                             mu_hysteresis=min(100.0, mu_max / 4)),
                               priority_formulation="recursive")
    return WholeBodyPlanner(kinematics, params, limits, cfg.arm.position_limit)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    return pin.exp3(rng.normal(size=3) * rng.uniform(0, 2))


def planner_inputs(cfg, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Initial states, goals and per-period measurements of every scenario."""
    out: dict[str, list] = {k: [] for k in ("kind", "max_tcp_time", "mu_max", "wheels", "q", "base", "v", "psi",
                                            "goal_position", "goal_rotation", "goal_base", "goal_rates", "measured",
                                            "measured_base", "measured_q", "traction", "dt")}
    limits = np.concatenate([np.full(4, cfg.platform.wheel_velocity_limit), cfg.arm.velocity_limit])
    for s in range(SCENARIOS):
        kind = s % len(GOAL_KINDS)
        q = POSTURE + rng.normal(0, 0.5, 6)
        if s % 7 == 3:
            q[2] = rng.normal(0, 0.02)             # elbow stretched: near a singularity (mu large)
        if s % 7 == 5:
            q[4] = rng.normal(0, 0.02)             # wrist singularity
        base = np.array([*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)])
        planner = make_planner(cfg)
        planner.reset(np.zeros(4), q, base)
        tcp = planner.tcp_pose()
        while True:
            if GOAL_KINDS[kind] == "hold":
                position, rotation = tcp.translation + rng.normal(0, 0.001, 3), tcp.rotation
            elif s % 2:
                direction = rng.normal(size=2)
                position = np.array([*(base[:2] + rng.uniform(1.0, 3.0) * direction / np.linalg.norm(direction)),
                                     rng.uniform(0.2, 1.1)])
                rotation = random_rotation(rng)
            else:
                position, rotation = tcp.translation + rng.normal(0, 0.15, 3), tcp.rotation @ random_rotation(rng).T
            goal_base = np.full(3, np.nan)
            if GOAL_KINDS[kind] in ("set_with_base", "track"):
                goal_base = np.array([*(position[:2] - rng.uniform(0.3, 0.8) * np.array([1.0, 0.2])),
                                      rng.uniform(-np.pi, np.pi)])
            try:
                planner.checked_goal(position, rotation, None if np.isnan(goal_base[0]) else goal_base)
                break
            except GoalRejected:
                continue
        out["kind"].append(kind)
        out["max_tcp_time"].append(0.02 if s % 5 in (1, 4) else 20.0)   # a new goal and a held one
        out["mu_max"].append(4.0 if s % 5 == 2 else 400.0)   # mu of this arm is ~3..1000
        out["wheels"].append(rng.uniform(-10, 10, 4))
        out["q"].append(q)
        out["base"].append(base)
        out["v"].append(rng.uniform(-0.4, 0.4, 10) * limits)
        out["psi"].append(rng.choice([0.0, 1.0, rng.uniform(0.0, 0.49), rng.uniform(0.51, 1.0)]))
        out["goal_position"].append(position)
        out["goal_rotation"].append(rotation)
        out["goal_base"].append(goal_base)
        out["goal_rates"].append(rng.normal(0, 0.1, 9))
        measured = rng.uniform(size=PERIODS) < 0.7
        out["measured"].append(measured)
        noise = 1e-4 if GOAL_KINDS[kind] == "hold" else 0.01
        out["measured_base"].append(base + rng.normal(0, noise, (PERIODS, 3)))
        out["measured_q"].append(q + rng.normal(0, noise, (PERIODS, 6)))
        traction = np.ones(PERIODS) if s % 3 else rng.uniform(0.2, 1.0, PERIODS)
        out["traction"].append(traction)
        out["dt"].append(np.where(rng.uniform(size=PERIODS) < 0.8, 0.004, 0.01))
    return {k: np.asarray(v) for k, v in out.items()}


def replay_planner(cfg, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The planner's state and status after every period of every scenario."""
    out: dict[str, list] = {k: [] for k in ("position", "velocity", "acceleration", "base_pose", "status", "state",
                                            "priority")}
    for s in range(SCENARIOS):
        planner = make_planner(cfg, float(inputs["max_tcp_time"][s]), float(inputs["mu_max"][s]))
        planner.reset(inputs["wheels"][s], inputs["q"][s], inputs["base"][s])
        planner.velocity = inputs["v"][s].copy()
        planner.switch.psi = float(inputs["psi"][s])
        kind = GOAL_KINDS[inputs["kind"][s]]
        position, rotation, base = inputs["goal_position"][s], inputs["goal_rotation"][s], inputs["goal_base"][s]
        rates = inputs["goal_rates"][s]
        if kind in ("set", "hold"):
            planner.set_goal(position, rotation)
        elif kind == "set_with_base":
            planner.set_goal(position, rotation, base)
        elif kind == "track":
            planner.track(TrajectorySample(position, rates[:3], rotation, rates[3:6], base, rates[6:]))
        for k in range(PERIODS):
            measured = ((inputs["measured_base"][s, k], inputs["measured_q"][s, k]) if inputs["measured"][s, k]
                        else None)
            status = planner.step(float(inputs["dt"][s, k]), measured, float(inputs["traction"][s, k]))
            out["position"].append(planner.position.copy())
            out["velocity"].append(planner.velocity.copy())
            out["acceleration"].append(planner.acceleration.copy())
            out["base_pose"].append(planner.base_pose.copy())
            out["status"].append([getattr(status, name) for name in STATUS_FLOATS])
            out["state"].append(status.state)
            out["priority"].append(status.priority)
    return {k: np.asarray(v) for k, v in out.items()}


def law_inputs(cfg, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Measured states and references, errors from exactly zero (and inside phi's linear part) to 0.5 rad."""
    scale = rng.choice([0.0, 1e-4, 5e-4, 2e-3, 0.02, 0.5], size=(LAW_CASES, 10))
    q = np.concatenate([rng.uniform(-20, 20, (LAW_CASES, 4)), POSTURE + rng.normal(0, 0.6, (LAW_CASES, 6))], axis=1)
    v = rng.normal(0, 1.0, (LAW_CASES, 10))
    arm = ArmDynamics(RobotModel.from_config(cfg).arm)
    return {"q": q, "v": v, "q_ref": q - scale * rng.normal(size=(LAW_CASES, 10)),
            "v_ref": v - rng.choice([0.0, 1e-3, 0.3], size=(LAW_CASES, 10)) * rng.normal(size=(LAW_CASES, 10)),
            "a_ref": rng.normal(0, 2.0, (LAW_CASES, 10)),
            "dt": np.where(rng.uniform(size=LAW_CASES) < 0.8, 0.004, 0.01),
            "identified_parameters": arm.inertial_parameters() * (1 + 0.1 * rng.normal(size=66)),
            "identified_viscous": rng.uniform(0, 1, 6), "identified_coulomb": rng.uniform(0, 2, 6)}


def replay_laws(cfg, inputs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Feed-forward and feedback of every law on every case (PID in sequence: its integral carries over)."""
    nominal = ArmDynamics(RobotModel.from_config(cfg).arm)
    identified = nominal.with_parameters(inputs["identified_parameters"], inputs["identified_viscous"],
                                         inputs["identified_coulomb"])
    def law(mode: str, arm: ArmDynamics | None = None):
        return build_controller(ControllerSettings(mode), combined_dynamics(cfg), cfg, arm)

    laws = {"hybrid": law("hybrid"), "identified": law("hybrid", identified), "smc": law("smc"), "pid": law("pid")}
    out: dict[str, list] = {f"{name}_{part}": [] for name in laws for part in ("feedforward", "feedback")}
    for c in range(LAW_CASES):
        state = ActuatorState(inputs["q"][c], inputs["v"][c])
        reference = ActuatorReference(inputs["q_ref"][c], inputs["v_ref"][c], inputs["a_ref"][c])
        for name, law in laws.items():
            result = law.compute(state, reference, float(inputs["dt"][c]))
            out[f"{name}_feedforward"].append(result.feedforward)
            out[f"{name}_feedback"].append(result.feedback)
    return {k: np.asarray(v) for k, v in out.items()}


def split(data: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {k[len(prefix):]: v for k, v in data.items() if k.startswith(prefix)}


@pytest.fixture(scope="module")
def reference() -> dict[str, np.ndarray]:
    with np.load(REFERENCE, allow_pickle=False) as data:
        return dict(data)


def test_planner_step_matches_the_frozen_outputs(reference) -> None:
    got = replay_planner(robot(), split(reference, "planner_in_"))
    expected = split(reference, "planner_out_")
    assert set(expected["state"]) >= {"idle", "moving", "reached"}          # the cases reach every state
    assert len(set(expected["priority"])) == 5                              # and every reason for psi
    for name in ("state", "priority"):
        np.testing.assert_array_equal(got[name], expected[name], err_msg=name)
    for name in ("position", "velocity", "base_pose", "status"):
        np.testing.assert_allclose(got[name], expected[name], **TOLERANCE, err_msg=name)
    dt = split(reference, "planner_in_")["dt"].reshape(-1, 1)
    np.testing.assert_allclose(got["acceleration"] * dt, expected["acceleration"] * dt, **TOLERANCE,
                               err_msg="acceleration * dt")


def test_control_laws_match_the_frozen_outputs(reference) -> None:
    got = replay_laws(robot(), split(reference, "law_in_"))
    expected = split(reference, "law_out_")
    # One change on purpose since the freeze: the PID's and plain SMC's wheel torque along the wheels' internal
    # mode is scaled to that mode's inertia (session 9; test_dynamics.py checks the mode from first principles).
    # Here n and the scale are written out: n = (1, -1, -1, 1)/2 and J_w over a wheel's diagonal inertia.
    platform = combined_dynamics(robot()).platform
    n, scale = np.array([1.0, -1.0, -1.0, 1.0]) / 2, platform.wheel_inertia / platform.mass_matrix()[0, 0]
    for law in ("pid", "smc"):
        wheels = expected[f"{law}_feedback"][:, :4]
        expected[f"{law}_feedback"][:, :4] = wheels - (1 - scale) * np.outer(wheels @ n, n)
    assert set(got) == set(expected)
    for name, value in expected.items():
        np.testing.assert_allclose(got[name], value, **TOLERANCE, err_msg=name)


def write(path: Path) -> None:
    """Draw the inputs and record this implementation's outputs for them."""
    cfg, rng = robot(), np.random.default_rng(11_4)
    planner_in, law_in = planner_inputs(cfg, rng), law_inputs(cfg, rng)
    data = {**{f"planner_in_{k}": v for k, v in planner_in.items()},
            **{f"planner_out_{k}": v for k, v in replay_planner(cfg, planner_in).items()},
            **{f"law_in_{k}": v for k, v in law_in.items()},
            **{f"law_out_{k}": v for k, v in replay_laws(cfg, law_in).items()}}
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **data)


def write_planner(path: Path) -> None:
    """Draw the planner's inputs again (the same seed, drawn first, so the laws' inputs are unchanged) and record
    this implementation's planner outputs for them, keeping the laws' stored data."""
    with np.load(path, allow_pickle=False) as stored:
        data = {k: v for k, v in stored.items() if k.startswith("law_")}
    cfg = robot()
    planner_in = planner_inputs(cfg, np.random.default_rng(11_4))
    data.update({f"planner_in_{k}": v for k, v in planner_in.items()})
    data.update({f"planner_out_{k}": v for k, v in replay_planner(cfg, planner_in).items()})
    np.savez_compressed(path, **data)


if __name__ == "__main__":
    writers = {"--write": write, "--write-planner": write_planner}
    if len(sys.argv) != 2 or sys.argv[1] not in writers:
        sys.exit("usage: python test/test_hot_path_equivalence.py --write | --write-planner")
    writers[sys.argv[1]](REFERENCE)
