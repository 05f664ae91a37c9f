"""``profile_stack``: where the process stack's CPU goes, per process, sampled from outside with py-spy.

The stack runs as ``sim`` runs it (every node its own process at 250 Hz, SCHED_FIFO, the controller's loop in
its control process), holding still. For ``--seconds`` every
process is sampled by ``py-spy record`` (100 samples a second; ``--nonblocking``: the process is not paused
to be read, so the loop's timing is what it is without the profiler, but py-spy then cannot always tell a
thread blocked in a native wait from one that runs; ``--native``: paused per sample, C and C++ frames too,
idle threads left out). Printed per process: its CPU over the window (/proc) and the functions with the largest
share of its running samples, self (the frame on top) and inclusive. ``-o DIR`` keeps each process's raw
collapsed stacks (flame graphs with any collapsed-stack viewer, or speedscope).

Why py-spy: it reads a running CPython's stacks from outside (no instrumentation, no restart, no change of
timing by a tracer in the process), samples native threads and every Python thread, and is a single
maintained binary wheel (benfred/py-spy); cProfile would run inside the loop and slow it several-fold.
One stack at a time: it runs under SCHED_FIFO and starves everything else on the machine.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from contextlib import ExitStack
from pathlib import Path

from mobmanip_ros.tools.bench_realtime import Extras, cpu_seconds, start

RATE = 100
"""py-spy samples a second."""


def collapsed(path: Path) -> list[tuple[list[str], int]]:
    """py-spy's raw output: one line per distinct stack, ``frame;frame;... count`` (outermost first)."""
    stacks = []
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if stack:
            stacks.append((stack.split(";"), int(count)))
    return stacks


def short_name(frame: str) -> str:
    """``function (path/file.py:line)`` -> ``function file.py:line``."""
    function, _, where = frame.partition(" (")
    return f"{function} {where.rstrip(')').rsplit('/', 1)[-1]}".strip()


def shares(stacks: list[tuple[list[str], int]], top: int) -> tuple[list[tuple[str, float]], list[tuple[str, float]]]:
    """(self, inclusive) shares of the samples per function, the ``top`` largest of each."""
    total = sum(count for _, count in stacks) or 1
    own, inclusive = Counter(), Counter()
    for frames, count in stacks:
        names = [short_name(frame) for frame in frames]
        own[names[-1]] += count
        for name in set(names):
            inclusive[name] += count
    return ([(n, c / total) for n, c in own.most_common(top)],
            [(n, c / total) for n, c in inclusive.most_common(top)])


def profile(seconds: float, out: Path, top: int, native: bool) -> None:
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    with ExitStack() as stack:
        _, pids, _ = start(stack, "processes", 250.0, Extras())
        time.sleep(3.0)
        cpu0, t0 = {n: cpu_seconds(p) for n, p in pids.items()}, time.monotonic()
        how = ["--native"] if native else ["--nonblocking"]
        spies = {name: subprocess.Popen([spy, "record", "--pid", str(pid), "--duration", str(int(seconds)),
                                         "--rate", str(RATE), *how, "--format", "raw", "--output",
                                         str(out / f"{name.replace(' ', '_')}.txt")],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
                 for name, pid in pids.items()}
        for name, process in spies.items():
            if process.wait(seconds + 30) != 0:
                print(f"{name}: py-spy failed: {process.stderr.read().decode()[-500:]}", file=sys.stderr)
        elapsed = time.monotonic() - t0
        cpu = {n: 100.0 * (cpu_seconds(p) - cpu0[n]) / elapsed for n, p in pids.items()}
    print(f"CPU over {elapsed:.1f} s, % of one core: total {sum(cpu.values()):.0f} %")
    for name in sorted(cpu, key=cpu.get, reverse=True):
        path = out / f"{name.replace(' ', '_')}.txt"
        if not path.exists():
            continue
        own, inclusive = shares(collapsed(path), top)
        print(f"\n{name}: {cpu[name]:.0f} % of a core")
        print("  self:      " + "; ".join(f"{n} {100 * s:.0f}%" for n, s in own))
        print("  inclusive: " + "; ".join(f"{n} {100 * s:.0f}%" for n, s in inclusive))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--top", type=int, default=8, help="functions shown per process")
    parser.add_argument("-o", "--output", default=None, help="keep the collapsed stacks here")
    parser.add_argument("--native", action="store_true", help="native frames too (C, C++: rclpy's executor, DDS, "
                        "numpy, pinocchio); the process is paused for each sample, and idle threads are told "
                        "apart reliably")
    args = parser.parse_args(argv)
    if os.geteuid() != 0:
        print("profile_stack: py-spy reads other processes' memory: run as root (or with CAP_SYS_PTRACE)",
              file=sys.stderr)
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(args.output or scratch)
        out.mkdir(parents=True, exist_ok=True)
        profile(args.seconds, out, args.top, args.native)


if __name__ == "__main__":
    main()
