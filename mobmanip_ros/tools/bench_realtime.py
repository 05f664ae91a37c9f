"""``bench_realtime``: the stack as it runs, one process vs separate processes, at 100 and 250 Hz.

Each case starts the simulated robot (``one-process``: composed in this process on the virtual bus;
``processes``: every node its own process on the unix bus, as ``sim`` and the mission start it, each under
SCHED_FIFO at config/stack.yaml's ``realtime_priority``; ``processes-normal``: the same under the normal
scheduler, realtime_priority 0), holds still for ``--hold`` s, then drives a goal ``--goal-offset`` away
(default 0.33 m) and lets it settle. At 100 Hz the controller runs config/sim.yaml's softened gains, at
250 Hz the package's (the paper's §5 gains, with config/hybrid_controller.yaml's extensions). Printed per
case:

- the controller's loop: achieved rate, late cycles (> 1.5 periods apart), worst gap (its /diagnostics);
  and the late share of the fake drives' own periods ("drives %": where lateness starts);
- CAN arm encoder frame -> torque frame on the bus, and frame -> /joint_states and /odom in another
  process (the probe's receive time against the message's stamp, the frame's time): median, p99, max. Each
  twice: from the sample's instant (the frame's stamp: the fake's plant step and send are counted), and from
  the wire (the instant the frame was sent, which the unix and virtual buses record beside its stamp and
  socketcan stamps: the stack's own path). With
  ``processes`` the probe runs at a real-time consumer's priority, below the stack's;
  under the normal scheduler beside five FIFO processes it would measure its own wait for a core;
- CPU (% of one core over the measured window) and RSS per process;
- the hold: the largest arm joint error (measured vs reference) over the hold's last second;
- the goal: the true TCP's distance from it after it settled (or the timeout), and the arm's chattering index
  from the goal until it settled (the total variation per second of the arm efforts /joint_states reports,
  N m/s: ``experiments/metrics.py``'s index, but of the drives' measured currents, not the commanded torque).

``--params FILE`` gives every process one more parameters file (a ``tune`` output, to re-check tuned gains on
the stack); ``--velocity-noise`` the fake drives' velocity noise (the §5 experiments use 0.05 rad/s);
``--busy N`` starts N normal-priority busy processes beside the stack and prints the CPU they got (what a
FIFO stack leaves the rest of the computer).

    python -m mobmanip_ros.tools.bench_realtime [--cases processes:100 processes:250 one-process:100 ...]
"""
from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import tempfile
import time
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from mobmanip_ros.control.realtime import demotion, task_cpu_seconds, use_fifo
from mobmanip_ros.core.kinematics import N_ARM
from mobmanip_ros.experiments.metrics import chattering_index
from mobmanip_ros.hardware.bus import listen, open_bus
from mobmanip_ros.hardware.protocol import MessageId, split_arbitration_id
from mobmanip_ros.hardware.wire import wire_time
from mobmanip_ros.nodes.sim import STACK
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics, topics
from mobmanip_ros.ros.activation import MANAGED, activate_in_order
from mobmanip_ros.ros.graph import RosGraph, params_from_file
from mobmanip_ros.ros.launcher import NodeProcesses, child_pids, stack_commands, unique_stack_channels

TRUTH_TCP = "/fake_hardware/ground_truth/tcp_pose"
PAPER_RATE = 250.0
MODES = ("one-process", "processes", "processes-normal")
CONSUMER_PRIORITY = 40
"""The probe's SCHED_FIFO priority with ``processes``: that of a real-time consumer of the topics, below
the stack's own (config/stack.yaml)."""
START_TIMEOUT = 20.0
"""s for the controller to track; a case whose controller never does is reported with its last reason."""


@dataclass
class CaseResult:
    case: str
    achieved_rate: float = float("nan")
    late_cycles: int = 0
    cycles: int = 0
    worst_gap_ms: float = float("nan")
    drive_clock_late: float = float("nan")     # % of the fake drives' periods late
    feedback_to_torque_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    to_joint_states_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    to_odom_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wire_to_torque_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wire_to_joint_states_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wire_to_odom_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cpu: dict[str, float] = field(default_factory=dict)       # % of a core
    busy_cpu: list[float] = field(default_factory=list)       # % of a core, each normal-priority busy process
    rss_mb: dict[str, float] = field(default_factory=dict)
    hold_error_mrad: float = float("nan")
    goal_error_mm: float = float("nan")
    chattering: float = float("nan")            # N m/s, arm efforts while moving to the goal
    reached: bool = False
    note: str = ""


class BusTimes:
    """Another host on a bus: per encoder frame its stamp (the sample's instant) and when it went on the wire
    (``wire.wire_time``), and the same per torque command to node 0. Taken by ``record``, from a receive thread
    (``listen``) or directly."""

    def __init__(self) -> None:
        self.encoder: list[tuple[float, float]] = []      # (stamp, wire) s, in arrival order
        self.torque: list[tuple[float, float]] = []

    def record(self, msg: can.Message) -> None:
        node, message = split_arbitration_id(msg.arbitration_id)
        if message == MessageId.GET_ENCODER_ESTIMATES:
            self.encoder.append((msg.timestamp, wire_time(msg)))
        elif message == MessageId.SET_INPUT_TORQUE and node == 0:
            self.torque.append((msg.timestamp, wire_time(msg)))

    def to_torque_ms(self, since: float, wire: bool) -> np.ndarray:
        """Per torque command sent after ``since`` (s, wall clock), ms since the newest encoder frame before it:
        from the frame's stamp (the sample's instant: the fake's plant step and send counted), or from when
        it went on the wire (``wire``: the stack's own path only)."""
        column = 1 if wire else 0
        encoder = np.array([e[column] for e in self.encoder])
        out = []
        for command in self.torque:
            if command[1] < since:
                continue
            k = np.searchsorted(encoder, command[column]) - 1
            if k >= 0:
                out.append(1e3 * (command[column] - encoder[k]))
        return np.array(out)

    def to_topic_ms(self, messages: list[tuple[float, object]], since: float) -> np.ndarray:
        """Per (receive instant, message) received after ``since`` (s, wall clock), ms from when the last
        encoder frame of the sample it is stamped with went on the wire; messages of no such sample (before
        the recording started) are left out."""
        completed: dict[tuple[int, int], float] = {}
        for stamp, wire in self.encoder:
            key = stamp_key(conversions.stamp_from_seconds(stamp))
            completed[key] = max(wire, completed.get(key, wire))
        return np.array([1e3 * (received - completed[key]) for received, msg in messages
                         if received >= since and (key := stamp_key(msg.header.stamp)) in completed])


def stamp_key(stamp: Time) -> tuple[int, int]:
    return stamp.sec, stamp.nanosec


RECORDED_IDS = (MessageId.GET_ENCODER_ESTIMATES, MessageId.SET_INPUT_TORQUE)
"""The frames ``BusTimes`` uses: filtered at the sender (unix) so the probe costs the stack no other sends."""


class BusRecorder:
    """``BusTimes`` of the named buses (name -> (interface, channel)), each received on its own bus instance."""

    def __init__(self, channels: BusChannels) -> None:
        self.times = {name: BusTimes() for name in channels}
        self._buses = {name: open_bus(interface, channel, 1e6, message_ids=RECORDED_IDS)
                       for name, (interface, channel) in channels.items()}
        self._listener = listen(self._buses, lambda name, msg: self.times[name].record(msg), self._failed)

    @staticmethod
    def _failed(exc: Exception) -> None:
        print(f"bench_realtime: the bus probe's receive failed: {exc!r}", file=sys.stderr, flush=True)

    def close(self) -> None:
        self._listener.stop()
        for bus in self._buses.values():
            bus.shutdown()


def cpu_seconds(pid: int) -> float:
    """s of CPU process ``pid`` has used."""
    return task_cpu_seconds(f"/proc/{pid}/stat")


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def stamp_latencies_ms(messages) -> np.ndarray:
    return np.array([1e3 * (t - conversions.seconds_from_stamp(m.header.stamp)) for t, m in messages])


@dataclass(frozen=True)
class Extras:
    """What a case adds to the stack's own parameters."""

    params_files: tuple[str, ...] = ()
    velocity_noise: float = 0.0         # rad/s, the fake drives' velocity_noise_std
    busy: int = 0                       # normal-priority busy processes beside the stack (issue 24 item 4)


BusChannels = dict[str, tuple[str, str]]
"""Per bus (arm, wheel): its CAN interface and channel."""


def start(stack: ExitStack, mode: str, rate: float, extras: Extras) -> tuple[RosGraph, dict[str, int], BusChannels]:
    """(probe graph, pid per process, (CAN interface, channel) of the arm and wheel buses) of a started case."""
    softened = rate < PAPER_RATE
    fake = {"velocity_noise_std": extras.velocity_noise}
    if mode == "one-process":
        common, per_node = params_from_file(str(config_file("sim.yaml")), {"control_rate": rate})
        if not softened:
            per_node["hybrid_controller"] = {"control_rate": rate}
        per_node["fake_hardware"] = {**per_node.get("fake_hardware", {}), **fake}
        g = stack.enter_context(RosGraph(list(STACK), common, per_node))
        return g, {"one process": os.getpid()}, bus_channels("virtual", g.channels)
    g = stack.enter_context(RosGraph([], domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0"))))
    channels = unique_stack_channels()
    files = ("sim.yaml", "stack.yaml") if softened else ("stack.yaml",)
    overrides = {"can_interface": "unix", "control_rate": rate, **channels}
    if mode == "processes-normal":
        overrides["realtime_priority"] = 0
    commands = stack_commands(extras.params_files, overrides=overrides, per_node={"fake_hardware": fake},
                              stack_params=files)
    logs = stack.enter_context(tempfile.TemporaryDirectory(prefix="bench_realtime_"))
    processes = stack.enter_context(NodeProcesses(commands, {**os.environ, "ROS_DOMAIN_ID": str(g.domain_id)},
                                                  logs))
    activate_in_order(g.probe.call, MANAGED)
    pids = processes.pids()
    pids.update({f"{name} loop": child for name, pid in list(pids.items()) for child in child_pids(pid)})
    return g, pids, bus_channels("unix", channels)


def bus_channels(interface: str, channels: dict[str, str]) -> BusChannels:
    return {bus: (interface, channels[f"{bus}_bus_channel"]) for bus in ("arm", "wheel")}


def run_case(mode: str, rate: float, hold: float, goal_timeout: float, goal_offset: np.ndarray,
             extras: Extras = Extras()) -> CaseResult:
    result = CaseResult(f"{mode} {rate:.0f} Hz")
    with ExitStack() as stack:
        g, pids, buses = start(stack, mode, rate, extras)
        for topic, kind in (("/diagnostics", DiagnosticArray), ("/whole_body/status", DiagnosticArray),
                            (TRUTH_TCP, PoseStamped), ("/whole_body/reference", JointTrajectory)):
            g.probe.record(topic, kind)
        for topic, kind in (("/joint_states", JointState), ("/odom", Odometry)):
            g.probe.record_wall(topic, kind)

        def controller_status():
            return next((s for _, arr in reversed(g.probe.messages["/diagnostics"][-20:]) for s in arr.status
                         if s.name == "hybrid_controller: control loop"), None)

        try:
            g.wait_for(lambda: (s := controller_status()) is not None and diagnostics.value(s, "mode") == "active"
                       and g.probe.latest(TRUTH_TCP) is not None, START_TIMEOUT, "the controller tracking")
        except AssertionError:
            status = controller_status()
            result.note = f"never tracked: {status.message if status else 'no controller status'}"
        busy = [start_busy(stack) for _ in range(extras.busy)]     # before the probe takes FIFO: they inherit it
        if mode == "processes":     # once the stack runs: the children must not start under the probe's policy
            in_effect, what = use_fifo(CONSUMER_PRIORITY)
            stack.callback(use_fifo, 0)
            if not in_effect:
                print(f"bench_realtime: the probe: {what}", flush=True)
            # The probe keeps every message it receives; its collector's pauses over them are the instrument's,
            # not the stack's latency (with one process they are the stack's own, so they stay there).
            gc.disable()
            stack.callback(gc.enable)
        bus = BusRecorder(buses)
        stack.callback(bus.close)
        time.sleep(1.0)
        t0, wall0 = time.monotonic(), time.time()
        cpu0 = {name: cpu_seconds(pid) for name, pid in {**pids, **busy_pids(busy)}.items()}
        time.sleep(hold)
        result.hold_error_mrad = hold_error(g, wall0 + hold - 1.0)
        if result.note or g.probe.latest(TRUTH_TCP) is None:
            return finish(result, g, bus, pids, cpu0, t0, wall0, busy)
        tcp = conversions.se3_from_pose(g.probe.latest(TRUTH_TCP).pose)
        goal = tcp.translation + goal_offset
        publisher = g.probe.create_publisher(PoseStamped, topics.resolved(topics.GOAL), 10)
        g.wait_for(lambda: publisher.get_subscription_count() > 0, 5.0, "the planner subscribed to the goal")
        time.sleep(0.3)     # discovery matched both ways: the planner's reader has the writer too
        moved_at = time.time()
        publisher.publish(conversions.pose_stamped("odom", g.probe.get_clock().now().to_msg(),
                                                   pin.SE3(tcp.rotation, goal)))
        result.reached = wait_reached(g, goal_timeout)
        result.chattering = arm_chattering(g, moved_at)
        result.goal_error_mm = 1e3 * float(np.linalg.norm(
            conversions.se3_from_pose(g.probe.latest(TRUTH_TCP).pose).translation - goal))
        return finish(result, g, bus, pids, cpu0, t0, wall0, busy)


def start_busy(stack: ExitStack) -> subprocess.Popen:
    """A normal-priority process that only spins (a user's perception node at full load, say), ended with the
    case."""
    process = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    stack.callback(process.wait)
    stack.callback(process.kill)
    return process


def busy_pids(busy: list[subprocess.Popen]) -> dict[str, int]:
    return {f"busy {i}": p.pid for i, p in enumerate(busy)}


def finish(result: CaseResult, g: RosGraph, bus: BusRecorder, pids: dict[str, int], cpu0: dict[str, float],
           t0: float, wall0: float, busy: list[subprocess.Popen]) -> CaseResult:
    """The figures measured since ``t0`` (monotonic) / ``wall0`` (time.time())."""
    elapsed = time.monotonic() - t0

    def share(name: str, pid: int) -> float:
        """% of one core ``pid`` used since ``t0``."""
        return 100.0 * (cpu_seconds(pid) - cpu0[name]) / elapsed
    result.cpu = {name: share(name, pid) for name, pid in pids.items()}
    result.busy_cpu = [share(name, pid) for name, pid in busy_pids(busy).items()]
    result.rss_mb = {name: rss_mb(pid) for name, pid in pids.items()}
    if demotion():      # the probe's own runaway guard fired: its figures are not a FIFO consumer's any more
        result.note = f"{result.note} the probe {demotion()}".strip()
    loop_statistics(g, t0, result)
    arm, wheel = bus.times["arm"], bus.times["wheel"]
    result.feedback_to_torque_ms = arm.to_torque_ms(wall0, wire=False)
    result.wire_to_torque_ms = arm.to_torque_ms(wall0, wire=True)
    result.to_joint_states_ms = stamp_latencies_ms([m for m in g.probe.messages_wall["/joint_states"]
                                                    if m[0] >= wall0])
    result.wire_to_joint_states_ms = arm.to_topic_ms(g.probe.messages_wall["/joint_states"], wall0)
    result.to_odom_ms = stamp_latencies_ms([m for m in g.probe.messages_wall["/odom"] if m[0] >= wall0])
    result.wire_to_odom_ms = wheel.to_topic_ms(g.probe.messages_wall["/odom"], wall0)
    return result


def hold_error(g: RosGraph, wall_since: float) -> float:
    """mrad: the largest arm joint's median |measured - reference| since ``wall_since`` (time.time())."""
    reference_msg = g.probe.latest("/whole_body/reference")
    if reference_msg is None:
        return float("nan")
    reference = dict(zip(reference_msg.joint_names, reference_msg.points[0].positions, strict=True))
    errors = [[abs(q - reference[name]) for name, q in zip(m.name, m.position, strict=True)]
              for t, m in g.probe.messages_wall["/joint_states"] if t >= wall_since]
    return 1e3 * float(np.max(np.median(errors, axis=0))) if errors else float("nan")


def arm_chattering(g: RosGraph, wall_since: float) -> float:
    """N m/s: the total variation of the arm's efforts in /joint_states since ``wall_since``, per second."""
    arm = [(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.effort) for t, m in
           g.probe.messages_wall["/joint_states"] if t >= wall_since and len(m.name) == N_ARM]
    if len(arm) < 2:
        return float("nan")
    stamps, efforts = np.array([a[0] for a in arm]), np.array([a[1] for a in arm])
    return chattering_index(stamps, efforts)


def wait_reached(g: RosGraph, timeout: float, settle: float = 1.0) -> bool:
    deadline, since = time.monotonic() + timeout, None
    time.sleep(0.3)
    while time.monotonic() < deadline:
        arr = g.probe.latest("/whole_body/status")
        reached = arr is not None and diagnostics.value(arr.status[0], "state") == "reached"
        since = (since or time.monotonic()) if reached else None
        if since is not None and time.monotonic() - since >= settle:
            return True
        time.sleep(0.05)
    return False


def loop_statistics(g: RosGraph, since: float, result: CaseResult) -> None:
    """Sum the controller's loop reports since ``since``, and the fake drives' clock's late cycles (a late
    drive period delays the controller's cycle too: the two columns say where lateness starts)."""
    rates, gaps, clock = [], [], [0, 0]
    for t, arr in g.probe.messages["/diagnostics"]:
        for s in arr.status if t >= since else ():
            if diagnostics.value(s, "cycles") is None:
                continue
            if s.name == "hybrid_controller: control loop":
                result.cycles += int(diagnostics.value(s, "cycles"))
                result.late_cycles += int(diagnostics.value(s, "late_cycles"))
                rates.append(float(diagnostics.value(s, "achieved_rate_hz")))
                gaps.append(float(diagnostics.value(s, "worst_gap_ms")))
            elif s.name == "fake_hardware: plant":
                clock[0] += int(diagnostics.value(s, "cycles"))
                clock[1] += int(diagnostics.value(s, "late_cycles"))
    result.achieved_rate = float(np.median(rates)) if rates else float("nan")
    result.worst_gap_ms = max(gaps) if gaps else float("nan")
    result.drive_clock_late = 100.0 * clock[1] / max(clock[0], 1)


def spread(values: np.ndarray) -> str:
    if not values.size:
        return "n/a"
    return f"{np.median(values):.2f} / {np.percentile(values, 99):.2f} / {values.max():.1f}"


def print_results(results: list[CaseResult]) -> None:
    print(f"\n{'case':22s} {'rate Hz':>8s} {'late %':>7s} {'gap ms':>7s} {'drives %':>8s} {'sample->torque ms':>18s} "
          f"{'->joint_states ms':>18s} {'->odom ms':>18s} {'hold mrad':>9s} {'goal mm':>8s} {'chatter N m/s':>13s}")
    for r in results:
        late = 100.0 * r.late_cycles / max(r.cycles, 1)
        print(f"{r.case:22s} {r.achieved_rate:8.1f} {late:7.2f} {r.worst_gap_ms:7.1f} {r.drive_clock_late:8.2f} "
              f"{spread(r.feedback_to_torque_ms):>18s} {spread(r.to_joint_states_ms):>18s} {spread(r.to_odom_ms):>18s} "
              f"{r.hold_error_mrad:9.2f} {r.goal_error_mm:8.2f} {r.chattering:13.1f}"
              f"{'' if r.reached else ' (not reached)'}")
        if r.note:
            print(f"{'':22s} {r.note}")
    print(f"\nfrom the wire (the stack's own path; the fake's plant step and send not counted):\n{'case':22s} "
          f"{'wire->torque ms':>18s} {'wire->joint_states':>18s} {'wire->odom ms':>18s}")
    for r in results:
        print(f"{r.case:22s} {spread(r.wire_to_torque_ms):>18s} {spread(r.wire_to_joint_states_ms):>18s} "
              f"{spread(r.wire_to_odom_ms):>18s}")
    print("\n(latencies: median / p99 / max)\nCPU, % of one core (RSS MB):")
    for r in results:
        total = sum(r.cpu.values())
        parts = ", ".join(f"{n} {c:.0f} % ({r.rss_mb[n]:.0f})" for n, c in r.cpu.items())
        print(f"  {r.case:22s} total {total:5.0f} %: {parts}")
        if r.busy_cpu:
            print(f"  {'':22s} beside it, {len(r.busy_cpu)} normal-priority busy process(es): "
                  + ", ".join(f"{c:.0f} %" for c in r.busy_cpu) + f" (together {sum(r.busy_cpu):.0f} % of the "
                  f"{100 * (os.cpu_count() or 1):.0f} % the machine has)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", nargs="+", help=f"mode:rate, mode one of {', '.join(MODES)}",
                        default=["one-process:100", "processes:100", "one-process:250", "processes:250",
                                 "processes-normal:250"])
    parser.add_argument("--hold", type=float, default=4.0, help="s holding still before the goal")
    parser.add_argument("--goal-timeout", type=float, default=25.0, help="s for the goal to be reached")
    parser.add_argument("--goal-offset", type=float, nargs=3, default=(0.3, 0.1, -0.05), metavar=("X", "Y", "Z"),
                        help="m from the start TCP to the goal, in odom (1.5 0 -0.1: issue 11's long goal)")
    parser.add_argument("--params", nargs="*", default=[], metavar="FILE",
                        help="more parameters files for every process (processes modes)")
    parser.add_argument("--velocity-noise", type=float, default=0.0, help="the fake drives' velocity noise (rad/s)")
    parser.add_argument("--busy", type=int, default=0,
                        help="normal-priority busy processes beside the stack: what a FIFO stack leaves the rest")
    args = parser.parse_args(argv)
    extras = Extras(tuple(str(Path(f).resolve()) for f in args.params), args.velocity_noise, args.busy)
    results = []
    for case in args.cases:
        mode, rate = case.split(":")
        if mode not in MODES:
            parser.error(f"unknown mode {mode!r} in {case!r}: one of {', '.join(MODES)}")
        if mode == "one-process" and extras.params_files:
            parser.error("--params is for the processes modes (one process composes config/sim.yaml)")
        print(f"bench_realtime: {mode} at {rate} Hz ...", flush=True)
        results.append(run_case(mode, float(rate), args.hold, args.goal_timeout, np.array(args.goal_offset),
                                extras))
    print_results(results)


if __name__ == "__main__":
    main()
