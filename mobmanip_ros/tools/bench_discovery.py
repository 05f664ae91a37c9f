"""``bench_discovery``: does another process's graph churn hold the process stack up? Measured from outside.

The stack runs as ``sim`` runs it (every node its own process at 250 Hz, SCHED_FIFO, no goal). For each of
``--trials`` runs it watches the controller's torque frames on the arm bus (their senders' stamps, so this
probe's own lateness does not count) for ``--seconds`` quiet, then for as long again while another process
(normal scheduler, the same domain) creates a node with five publishers and five subscriptions and destroys
it every 0.3 s, as a user's ``ros2 topic list``, RViz or a test probe joins and leaves the graph. Per trial it
prints the longest gap of each phase, the gaps over 50 ms, and for the first of those the CPU each stack
process used during it (10 ms ticks): an idle machine with a stalled controller is a wait, not starvation.

Found with it (docs/safety.md, "Open: the middleware can hold the controller up"): in about one trial in
five the controller's torques stop for 240-390 ms with the machine idle. A backtrace taken during one showed
the controller's CAN receive thread inside a DDS write (Fast-DDS ``DataWriterImpl::write``), waiting for a
writer mutex held by the middleware's event thread, which slept in ``SharedMemGlobal::open_port_internal``
(opening the joining process's shared-memory port); the write holds the GIL, so every Python thread of the
process waited.

One stack at a time: it runs under SCHED_FIFO and starves everything else on the machine.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import threading
import time
from contextlib import ExitStack

import numpy as np

from mobmanip_ros.tools.bench_realtime import BusRecorder, Extras, cpu_seconds, start

STALL = 0.05
"""s: a gap in the torque stream at least this long is a stall (the controller's max_state_age)."""
CHURN_PERIOD = 0.3
"""s between two nodes of the churning process."""


def churn(seconds: float) -> None:
    """The other process: a node with 5 publishers and 5 subscriptions, made and destroyed every CHURN_PERIOD."""
    import rclpy
    from std_msgs.msg import String

    rclpy.init()
    end, i = time.monotonic() + seconds, 0
    while time.monotonic() < end:
        node = rclpy.create_node(f"churn_{i}")
        for k in range(5):
            node.create_publisher(String, f"churn/p{i}_{k}", 10)
            node.create_subscription(String, f"churn/s{i}_{k}", lambda _msg: None, 10)
        time.sleep(CHURN_PERIOD)
        node.destroy_node()
        i += 1
    rclpy.shutdown()


class CpuSampler:
    """Every stack process's CPU seconds, every 10 ms, from a thread at SCHED_FIFO 99 (where permitted)."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids, self.samples = pids, []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(99))
        except PermissionError:
            pass
        while not self._stop.wait(0.01):
            self.samples.append((time.time(), {name: cpu_seconds(pid) for name, pid in self.pids.items()}))

    def used(self, t0: float, t1: float) -> dict[str, float]:
        """CPU seconds per process between the samples nearest ``t0`` and ``t1``."""
        a = min(self.samples, key=lambda s: abs(s[0] - t0))[1]
        b = min(self.samples, key=lambda s: abs(s[0] - t1))[1]
        return {name: b[name] - a[name] for name in self.pids}

    def close(self) -> None:
        self._stop.set()
        self._thread.join()


def gaps(stamps: list[float], t0: float, t1: float) -> tuple[float, list[tuple[float, float]]]:
    """The longest gap (s) between frames in [t0, t1) and the stalls: (start, length) of each."""
    t = np.array([s for s in stamps if t0 <= s < t1])
    if t.size < 2:
        return float("nan"), []
    d = np.diff(t)
    return float(d.max()), [(float(t[i]), float(d[i])) for i in np.flatnonzero(d >= STALL)]


def milliseconds(stalls: list[tuple[float, float]]) -> list[int]:
    return [round(length * 1e3) for _, length in stalls]


def trial(seconds: float) -> str:
    with ExitStack() as stack:
        g, pids, buses = start(stack, "processes", 250.0, Extras())
        recorder = BusRecorder({"arm": buses["arm"]})
        stack.callback(recorder.close)
        sampler = CpuSampler(pids)
        stack.callback(sampler.close)
        time.sleep(3.0)
        t0 = time.time()
        time.sleep(seconds)
        t1 = time.time()
        subprocess.run([sys.executable, "-m", "mobmanip_ros.tools.bench_discovery", "--churn", str(seconds)],
                       check=True)
        t2 = time.time()
        torque = [wire for _, wire in recorder.times["arm"].torque]      # s, when each went on the wire
        encoder = [wire for _, wire in recorder.times["arm"].encoder]
        if not [s for s in torque if t0 <= s < t1]:
            return "no torque frames: the controller never armed (a start-up fault)"
        quiet, _ = gaps(torque, t0, t1)
        busy, stalls = gaps(torque, t1, t2)
        feedback, feedback_stalls = gaps(encoder, t1, t2)
        line = (f"quiet {quiet * 1e3:6.1f} ms, churn {busy * 1e3:6.1f} ms, stalls {milliseconds(stalls)}; "
                f"feedback under churn {feedback * 1e3:6.1f} ms, stalls {milliseconds(feedback_stalls)}")
        if stalls:
            start_, length = stalls[0]
            used = sampler.used(start_, start_ + length)
            line += "; CPU over the first: " + ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in used.items())
        return line


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=8.0, help="of each phase")
    parser.add_argument("--churn", type=float, default=None, help=argparse.SUPPRESS)    # the other process
    args = parser.parse_args(argv)
    if args.churn is not None:
        churn(args.churn)
        return
    print(f"longest gap in the controller's torque stream, quiet / under another process's graph churn; "
          f"stalls >= {STALL * 1e3:.0f} ms", flush=True)
    for i in range(args.trials):
        print(f"  trial {i + 1}: {trial(args.seconds)}", flush=True)


if __name__ == "__main__":
    main()
