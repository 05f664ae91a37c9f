"""``bench_transport``: CPU and latency of a cross-process CAN transport carrying the stack's traffic.

Per bus (wheels: 4 drives, arm: 6), four processes in the stack's shape, each opening its bus through
``open_bus`` and listening through ``listen`` as the nodes do:

- ``drive`` (fake_hardware): each period one encoder estimate and one Iq frame per drive, a heartbeat
  per drive at the drives' heartbeat rate; takes host commands only;
- ``controller`` (hybrid_controller): takes encoder estimates and heartbeats; the period's last
  encoder estimate makes it send one torque command per drive, from the notifier thread as the node does;
- ``state`` (wheel_odometry / arm_joint_state): takes encoder estimates, Iq and heartbeats;
- ``recorder``: takes every frame.

Every frame carries its send time (``time.time()``) as its data, so the one-way latency does not rely
on the transport's timestamps. Lost frames are what the senders sent and a receiver's filter takes,
less what it received. CPU is the time on a core of all threads of every client process and any
server over the measured window (/proc/<pid>/task/*/schedstat, ns). Transports: ``unix``
(``UnixCanBus``) and, where python-can-remote is installed, ``remote``: one python-can-remote
server per bus on 127.0.0.1 with a ``virtual`` bus behind it.

    python -m mobmanip_ros.tools.bench_transport [--rate 250] [--duration 10] [--no-filters]
"""
from __future__ import annotations

import argparse
import importlib.util
import multiprocessing
import os
import queue
import shutil
import struct
import tempfile
import time
from array import array
from collections import Counter
from dataclasses import dataclass

import can
import numpy as np

from mobmanip_ros.core.robot_config import load_robot_config
from mobmanip_ros.hardware.bus import listen, open_bus
from mobmanip_ros.hardware.drives import load_drive_layout
from mobmanip_ros.hardware.protocol import MessageId
from mobmanip_ros.resources import config_file

SEND_TIME = struct.Struct("<d")
"""A frame's data: its send time, s since the epoch."""
HOST_COMMANDS = (MessageId.SET_AXIS_STATE, MessageId.SET_CONTROLLER_MODE, MessageId.SET_INPUT_VEL,
                 MessageId.SET_INPUT_TORQUE, MessageId.CLEAR_ERRORS)
FEEDBACK = (MessageId.GET_ENCODER_ESTIMATES, MessageId.GET_IQ, MessageId.HEARTBEAT)
CONTROLLER_INPUT = (MessageId.GET_ENCODER_ESTIMATES, MessageId.HEARTBEAT)
STARTUP_TIMEOUT = 60.0
"""s to wait for every process to open its bus, or to report."""
START_DELAY = 0.3
"""s between the go signal and the first frame."""
DRAIN = 0.5
"""s after the last frame before the receivers report."""
REMOTE_HOST = "127.0.0.1"


@dataclass(frozen=True)
class Client:
    """One process on one bus: what it receives and what it sends."""

    bus: str
    role: str
    message_ids: tuple[int, ...] | None
    """CAN Simple message ids it takes; None: every frame."""
    sends: tuple[tuple[int, int], ...]
    """(arbitration id, every how many periods)."""
    trigger: int | None = None
    """Arbitration id whose arrival makes it send ``sends``; None: it sends them at the rate."""

    @property
    def name(self) -> str:
        return f"{self.bus} {self.role}"

    def takes(self, arbitration_id: int) -> bool:
        """Whether its filter lets the frame through."""
        return self.message_ids is None or arbitration_id & 0x1F in self.message_ids


@dataclass
class ClientResult:
    """What one process sent and received."""

    name: str
    sent: Counter
    received: Counter
    latencies: array
    """s, of the frames sent inside the measured window."""
    send_errors: int
    rx_overflows: int | None
    """the bus's own count of frames its receive buffer lost (unix only)."""


@dataclass
class TransportResult:
    """One transport's run: every process's figures."""

    transport: str
    cpu: dict[str, float]
    """% of one core per process over the measured window."""
    wakeups: dict[str, float]
    """per s and process: how often its threads slept and were woken."""
    clients: list[ClientResult]
    lost: dict[str, int]
    duration: float
    """s the senders sent for (the CPU window is that less the warm-up)."""

    def latencies(self) -> np.ndarray:
        """s, every receiver's frames of the measured window."""
        return np.concatenate([np.asarray(c.latencies) for c in self.clients])


def stack_shape(rate: float, filtered: bool = True) -> list[Client]:
    """The four processes of each bus, with the filters the nodes use (or none)."""
    robot = load_robot_config(config_file("robot.yaml"))
    layout = load_drive_layout(config_file("drives.yaml"), robot.actuator_names)
    heartbeat_every = max(1, round(rate / layout.heartbeat_rate))
    clients = []
    for bus in ("wheels", "arm"):
        nodes = [d.node_id for d in layout.on_bus(bus)]
        feedback = tuple((n << 5 | m, heartbeat_every if m == MessageId.HEARTBEAT else 1)
                         for n in nodes for m in FEEDBACK)
        torque = tuple((n << 5 | MessageId.SET_INPUT_TORQUE, 1) for n in nodes)
        last_estimate = nodes[-1] << 5 | MessageId.GET_ENCODER_ESTIMATES
        for role, ids, sends, trigger in (("drive", HOST_COMMANDS, feedback, None),
                                          ("controller", CONTROLLER_INPUT, torque, last_estimate),
                                          ("state", FEEDBACK, (), None), ("recorder", None, (), None)):
            clients.append(Client(bus, role, tuple(int(i) for i in ids) if filtered and ids else None, sends,
                                  trigger))
    return clients


def run_client(client: Client, interface: str, channel: str, rate: float, duration: float, warmup: float,
               clock, go, done, reports) -> None:
    """One process: listen, report ready, send (at the rate from the shared start time, or when triggered)."""
    bus = open_bus(interface, channel, 1e6, message_ids=client.message_ids)
    received: Counter = Counter()
    sent: Counter = Counter()
    errors = [0]
    latencies = array("d")
    window_start = [float("inf")]

    def send(period: int) -> None:
        for arbitration_id, every in client.sends:
            if period % every == 0:
                try:
                    bus.send(can.Message(arbitration_id=arbitration_id, is_extended_id=False,
                                         data=SEND_TIME.pack(time.time())))
                    sent[arbitration_id] += 1
                except can.CanError:
                    errors[0] += 1

    def on_message(_bus: str, msg: can.Message) -> None:
        now = time.time()
        received[msg.arbitration_id] += 1
        sent_at = SEND_TIME.unpack_from(msg.data)[0]
        if sent_at >= window_start[0]:
            latencies.append(now - sent_at)
        if msg.arbitration_id == client.trigger:
            send(received[msg.arbitration_id])

    def on_error(_exc: Exception) -> None:
        errors[0] += 1

    listener = listen({"bus": bus}, on_message, on_error)
    reports.put(("ready", client.name))
    go.wait()
    start = clock.value
    window_start[0] = start + warmup
    for k in range(round(duration * rate) if client.sends and client.trigger is None else 0):
        time.sleep(max(0.0, start + k / rate - time.time()))
        send(k)
    done.wait()
    listener.stop()
    overflows = getattr(bus, "rx_overflows", None)
    bus.shutdown()
    reports.put(("result", ClientResult(client.name, sent, received, latencies, errors[0], overflows)))


def serve_remote(channel: str, ports) -> None:
    """A python-can-remote server on loopback with a virtual bus behind it; reports its port."""
    from can_remote import RemoteServer  # optional: only this transport needs it

    server = RemoteServer(REMOTE_HOST, 0, channel=channel, interface="virtual")
    ports.put(server.server_port)
    server.serve_forever()


def usage(pid: int) -> tuple[float, int]:
    """(s on a core, times it went to sleep waiting) of all threads of a process so far."""
    tasks = f"/proc/{pid}/task"
    seconds, sleeps = 0.0, 0
    for task in os.listdir(tasks):
        with open(f"{tasks}/{task}/schedstat") as schedstat:
            seconds += 1e-9 * int(schedstat.read().split()[0])
        with open(f"{tasks}/{task}/status") as status:
            sleeps += next(int(line.split()[1]) for line in status if line.startswith("voluntary_ctxt_switches"))
    return seconds, sleeps


def collect(reports, processes: dict[str, multiprocessing.Process]) -> list:
    """One report of every process; a process that died is named instead of waited for."""
    got = []
    for _ in processes:
        try:
            got.append(reports.get(timeout=STARTUP_TIMEOUT)[1])
        except queue.Empty:
            codes = {name: p.exitcode for name, p in processes.items()}
            raise RuntimeError(f"a benchmark process did not report; exit codes {codes}") from None
    return got


def run_transport(transport: str, clients: list[Client], rate: float, duration: float,
                  warmup: float) -> TransportResult:
    """Start every process of ``clients`` (and the servers) on ``transport``, measure, stop them."""
    spawn = multiprocessing.get_context("spawn")
    servers: dict[str, multiprocessing.Process] = {}
    directory = tempfile.mkdtemp(prefix="bench-can-")
    try:
        channels = {}
        for bus in ("wheels", "arm"):
            if transport == "unix":
                channels[bus] = os.path.join(directory, bus)
            else:
                ports = spawn.Queue()
                servers[f"{bus} server"] = spawn.Process(target=serve_remote, args=(f"bench_{bus}", ports),
                                                         daemon=True)
                servers[f"{bus} server"].start()
                channels[bus] = f"ws://{REMOTE_HOST}:{ports.get(timeout=STARTUP_TIMEOUT)}/"
        clock, go, done, reports = spawn.Value("d", 0.0), spawn.Event(), spawn.Event(), spawn.Queue()
        processes = {c.name: spawn.Process(target=run_client, daemon=True, args=(
            c, transport, channels[c.bus], rate, duration, warmup, clock, go, done, reports)) for c in clients}
        for p in processes.values():
            p.start()
        collect(reports, processes)
        start = clock.value = time.time() + START_DELAY
        go.set()
        pids = {name: p.pid for name, p in {**processes, **servers}.items()}
        time.sleep(max(0.0, start + warmup - time.time()))
        before, t0 = {n: usage(pid) for n, pid in pids.items()}, time.time()
        time.sleep(max(0.0, start + duration - time.time()))
        after, window = {n: usage(pid) for n, pid in pids.items()}, time.time() - t0
        cpu = {n: 100 * (after[n][0] - before[n][0]) / window for n in pids}
        sleeps = {n: (after[n][1] - before[n][1]) / window for n in pids}
        time.sleep(DRAIN)
        done.set()
        results = {result.name: result for result in collect(reports, processes)}
        for p in processes.values():
            p.join(STARTUP_TIMEOUT)
    finally:
        for server in servers.values():
            server.terminate()
            server.join(STARTUP_TIMEOUT)
        shutil.rmtree(directory, ignore_errors=True)
    ordered = [results[c.name] for c in clients]
    return TransportResult(transport, cpu, sleeps, ordered, lost_frames(clients, ordered), duration)


def lost_frames(clients: list[Client], results: list[ClientResult]) -> dict[str, int]:
    """Per receiver: frames the other processes on its bus sent that its filter takes, less those it got."""
    lost = {}
    for client, result in zip(clients, results, strict=True):
        expected = sum(n for other, other_result in zip(clients, results, strict=True)
                       if other.bus == client.bus and other is not client
                       for arbitration_id, n in other_result.sent.items() if client.takes(arbitration_id))
        lost[client.name] = expected - sum(result.received.values())
    return lost


def microseconds(latencies: np.ndarray) -> str:
    """Median, p99 and max in µs, table columns."""
    if latencies.size == 0:
        return f"{'-':>8} {'-':>8} {'-':>8}"
    median, p99 = np.percentile(latencies, (50, 99))
    return f"{1e6 * median:8.0f} {1e6 * p99:8.0f} {1e6 * latencies.max():8.0f}"


def print_transport(result: TransportResult) -> None:
    """Per process: CPU, wake-ups, frame rates, lost frames, latency."""
    print(f"\n{result.transport}:")
    print(f"{'process':<18} {'CPU %':>6} {'wake/s':>6} {'sent/s':>7} {'recv/s':>7} {'lost':>6} {'ovfl':>5} "
          f"{'med µs':>8} {'p99 µs':>8} {'max µs':>8}")
    for client in result.clients:
        overflows = "-" if client.rx_overflows is None else client.rx_overflows
        print(f"{client.name:<18} {result.cpu[client.name]:6.1f} {result.wakeups[client.name]:6.0f} "
              f"{sum(client.sent.values()) / result.duration:7.0f} "
              f"{sum(client.received.values()) / result.duration:7.0f} {result.lost[client.name]:6d} "
              f"{overflows:>5} {microseconds(np.asarray(client.latencies))}")
    for name in result.cpu:
        if name.endswith("server"):
            print(f"{name:<18} {result.cpu[name]:6.1f} {result.wakeups[name]:6.0f}")
    print(f"{'total':<18} {sum(result.cpu.values()):6.1f} {sum(result.wakeups.values()):6.0f} "
          f"{sum(sum(c.sent.values()) for c in result.clients) / result.duration:7.0f} "
          f"{sum(sum(c.received.values()) for c in result.clients) / result.duration:7.0f} "
          f"{sum(result.lost.values()):6d} {'':>5} {microseconds(result.latencies())}")


def print_comparison(results: list[TransportResult]) -> None:
    """The transports side by side."""
    print(f"\n{'':<28}" + "".join(f"{r.transport:>12}" for r in results))
    rows = [("total CPU, % of one core", lambda r: f"{sum(r.cpu.values()):.1f}"),
            ("wake-ups per s", lambda r: f"{sum(r.wakeups.values()):.0f}"),
            ("one-way latency median, µs", lambda r: f"{1e6 * np.median(r.latencies()):.0f}"),
            ("one-way latency p99, µs", lambda r: f"{1e6 * np.percentile(r.latencies(), 99):.0f}"),
            ("one-way latency max, µs", lambda r: f"{1e6 * r.latencies().max():.0f}"),
            ("lost frames", lambda r: f"{sum(r.lost.values())}"),
            ("send errors", lambda r: f"{sum(c.send_errors for c in r.clients)}")]
    for label, value in rows:
        print(f"{label:<28}" + "".join(f"{value(r):>12}" for r in results))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=float, default=250.0, help="control rate, Hz (default 250)")
    parser.add_argument("--duration", type=float, default=10.0, help="s of traffic per transport (default 10)")
    parser.add_argument("--warmup", type=float, default=1.0, help="s of traffic before CPU is measured")
    parser.add_argument("--no-filters", action="store_true", help="every process takes every frame")
    parser.add_argument("--transport", action="append", choices=("unix", "remote"),
                        help="transport(s) to measure (default: unix, and remote where installed)")
    args = parser.parse_args(argv)
    remote_installed = importlib.util.find_spec("can_remote") is not None
    if "remote" in (args.transport or []) and not remote_installed:
        parser.error("--transport remote needs python-can-remote: pip install python-can-remote")
    transports = args.transport or ["unix"] + (["remote"] if remote_installed else [])
    clients = stack_shape(args.rate, filtered=not args.no_filters)
    print(f"{len(clients)} processes, {args.rate:.0f} Hz, {args.duration:.0f} s per transport "
          f"({args.warmup:.0f} s warm-up), filters {'off' if args.no_filters else 'as the nodes use'}")
    results = [run_transport(t, clients, args.rate, args.duration, args.warmup) for t in transports]
    for result in results:
        print_transport(result)
    print_comparison(results)


if __name__ == "__main__":
    main()
