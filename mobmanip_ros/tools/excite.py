"""``ros2 run mobmanip_ros mobmanip_excite -o run``: optimise an excitation (Eq. 33-37) and record it on the fake
hardware.

Writes ``<out>/excitation.yaml`` (with the fake's true payload, friction and Eq. 38 errors, for identify's
report) and the bag ``<out>/bag`` (/joint_states, /effort_command) of ``--periods`` periods, from a run of
fake_hardware, arm_joint_state, wheel_odometry, the hybrid controller in PID mode (smooth
torques: sliding-mode chatter spoils identification) and excitation_player, in one process. Then:
``identify <out>/bag -o params.yaml``. For Eq. 38's current calibration, record a second run of the same
excitation with a known mass at the flange (``--excitation <out>/excitation.yaml --calibration-mass 2``)
and pass it to ``identify --payload-bag``. On the real robot, run excitation_player and bag_recorder
against the real drives instead.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mobmanip_ros.control.realtime import use_fifo
from mobmanip_ros.core.identification.design import HELD_OUT, PERIODS, design_excitation, excitation_condition
from mobmanip_ros.core.identification.estimation import base_parameters
from mobmanip_ros.core.identification.excitation import load_excitation, save_excitation
from mobmanip_ros.core.models import nominal_arm
from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.nodes.arm_joint_state import ArmJointState
from mobmanip_ros.nodes.bag_recorder import BagRecorder
from mobmanip_ros.nodes.excitation_player import ExcitationPlayer
from mobmanip_ros.nodes.fake_hardware import FakeHardware
from mobmanip_ros.nodes.fake_hardware import specs as fake_specs
from mobmanip_ros.nodes.hybrid_controller import HybridControllerNode
from mobmanip_ros.nodes.wheel_odometry import WheelOdometry
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros.graph import RosGraph, params_from_file
from mobmanip_ros.sim.true_robot import TRUTH_KEYS


def fake_truth_parameters(overrides: dict) -> dict:
    """What the fake hardware runs with (its defaults, then ``overrides``) that identify compares against: the
    payload, the calibration mass, the joint friction and the arm drives' Eq. 38 errors."""
    values = {spec.name: spec.default for spec in fake_specs()} | overrides
    out = {key: values[key] for key in TRUTH_KEYS}
    for key in ("torque_constant_scale", "torque_offset_error"):      # the arm's drives
        out[key] = list(values[key])[-6:]
    return out


def controller_priority() -> int:
    """The hybrid controller's SCHED_FIFO priority in the process stack (config/stack.yaml)."""
    return int(params_from_file(str(config_file("stack.yaml")))[1]["hybrid_controller"]["realtime_priority"])


WATCH_PERIOD = 0.05
"""s between looks at the controller (a hold of a few periods is seen)."""
RECOVERY_TIME = 2.0
"""s the controller may stay out of tracking and still resume by itself (a hold resumes after its on-time samples,
a stale-state brake re-arms on fresh inputs, within about 0.3 s here); longer, it has stopped for good."""


class ControllerWatch:
    """Whether the controller stopped for good: out of tracking for longer than ``RECOVERY_TIME``. A shorter
    interruption (a hold after a stall of the one-process composition, which a ``max_sample_gap`` of 45 ms makes
    it take now and then) is only noted: it spoils the period it falls in, which identify drops (a gap, or the
    arm off the excitation), and the run goes on to the periods after it."""

    def __init__(self) -> None:
        self.interruptions: list[str] = []
        self._out_since: float | None = None

    def out_for_good(self, active: bool, reason: str, now: float) -> bool:
        if active:
            self._out_since = None
            return False
        if self._out_since is None:
            self._out_since = now
            self.interruptions.append(reason)
        return now - self._out_since > RECOVERY_TIME


def _stopped(elapsed: float, period: float, reason: str, out: Path) -> int:
    """Report a controller that stopped mid-run; 0 if the bag still holds enough whole periods for identify."""
    whole = int(elapsed // period)
    print(f"\nexcite: the controller stopped at {elapsed:.1f} s ({reason})", file=sys.stderr)
    if whole >= HELD_OUT + 1:
        print(f"excite: the bag ({out / 'bag'}) holds {whole} whole periods before it; identify uses those",
              file=sys.stderr)
        return 0
    print(f"excite: only {whole} whole period(s) before it, identify needs {HELD_OUT + 1}: run again on a less "
          "loaded machine", file=sys.stderr)
    return 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", default="excitation_run", help="output folder")
    parser.add_argument("--candidates", type=int, default=40, help="random excitation shapes tried")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--periods", type=int, default=PERIODS, help="periods of the excitation to play")
    parser.add_argument("--excitation", default=None, help="play this excitation file instead of optimising one")
    parser.add_argument("--calibration-mass", type=float, default=0.0,
                        help="known mass the fake hardware adds at the flange (kg), for identify --payload-bag")
    parser.add_argument("--calibration-com", type=float, nargs=3, default=[0.08, 0.0, 0.05],
                        help="its centre of mass in the flange frame (m)")
    args = parser.parse_args(argv)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot_config(config_file("robot.yaml"))
    arm = nominal_arm(robot)
    base = base_parameters(arm)
    if args.excitation:
        traj = load_excitation(args.excitation)
        cond = excitation_condition(arm, base, traj)
    else:
        traj, cond = design_excitation(arm, base, robot.arm.home_posture, robot.arm.velocity_limit, args.seed,
                                       args.candidates, progress=lambda s: print(s, file=sys.stderr, flush=True))
    common, per_node = params_from_file(str(config_file("sim.yaml")))
    per_node.setdefault("hybrid_controller", {})["law"] = "pid"
    fake = per_node.setdefault("fake_hardware", {})
    fake.update(calibration_mass=args.calibration_mass, calibration_com=list(args.calibration_com))
    save_excitation(str(out / "excitation.yaml"), traj, cond, fake_hardware=fake_truth_parameters(fake))
    length = args.periods * traj.period
    print(f"excite: cond(W) {cond:.1f}; playing {args.periods} x {traj.period:.1f} s on the fake hardware",
          file=sys.stderr)
    per_node["excitation_player"] = {"excitation_file": str(out / "excitation.yaml"), "periods": args.periods}
    per_node["bag_recorder"] = {"output": str(out / "bag"), "topics": ["/joint_states", "/effort_command"],
                                "discovery_period": 0.2}
    stack = [FakeHardware, WheelOdometry, ArmJointState, HybridControllerNode, BagRecorder, ExcitationPlayer]
    with RosGraph(stack, common, per_node) as g:
        # The run is a real-time loop in this one process: at the controller's priority, as its own process
        # runs on the robot (config/stack.yaml), so that other work on the machine cannot make its samples
        # late and spoil periods of the recording; under the normal scheduler where that is refused.
        print(f"excite: scheduling: {use_fifo(controller_priority())[1]}", file=sys.stderr)
        player, controller = g.nodes["excitation_player"], g.nodes["hybrid_controller"]
        watch = ControllerWatch()
        deadline = time.monotonic() + length + 20.0
        while not player.finished and time.monotonic() < deadline:
            time.sleep(WATCH_PERIOD)
            elapsed = player.elapsed()
            if elapsed > 0.0 and watch.out_for_good(controller.is_active, controller.reason, time.monotonic()):
                return _stopped(elapsed, traj.period, controller.reason, out)
            print(f"\rexcite: {max(elapsed, 0.0):5.1f} / {length:.1f} s", end="", file=sys.stderr)
        time.sleep(1.0)
    print(f"\nexcite: bag written to {out / 'bag'}", file=sys.stderr)
    if watch.interruptions:
        print(f"excite: the controller stopped tracking {len(watch.interruptions)} time(s) and resumed "
              f"({'; '.join(watch.interruptions)}); identify drops the periods that spoiled", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
