"""Run nodes as separate OS processes, each started as ``ros2 run mobmanip_ros <name>`` starts it.

``NodeProcesses`` starts every node's executable (the console script's own ``main``, with
``--ros-args --params-file ...``) as a child process, watches them, forwards SIGINT/SIGTERM, and
leaves no orphan on any exit path: each child asks the kernel to send it SIGTERM when the
launcher's thread that started it dies (``PR_SET_PDEATHSIG``; start them from the main thread), so
even a SIGKILLed launcher takes its children along.
When a child dies, ``dead()`` names it; ``stop()`` then ends the others in the order that keeps
the robot safe (the controller first: its shutdown commands every drive IDLE), each with SIGINT,
SIGKILL after ``timeout``. ``run_until_signal`` is the body of ``sim``: start, activate the managed nodes
in order over their lifecycle services (``ros.activation``; each process configures itself at start), watch,
stop.
"""
from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mobmanip_ros.resources import config_file

PR_SET_PDEATHSIG = 1
STACK = ("fake_hardware", "wheel_odometry", "arm_joint_state", "task_arbitration", "hybrid_controller",
         "platform_guard")
"""The simulated robot's nodes, in start order."""
PROCESS_ONLY = ("platform_guard",)
"""Nodes that run only as processes of their own: the guard must outlive the controller's process (in one
process it would die and stall with it), so the one-process composition (``nodes.sim``) has no guard."""
NODE_CONFIGS = {"fake_hardware": "fake_hardware.yaml", "task_arbitration": "task_arbitration.yaml",
                "hybrid_controller": "hybrid_controller.yaml"}
"""The package's own params file of each node that has one."""
STACK_PARAMS = ("stack.yaml",)
"""The simulation's params files, after each node's own (config/stack.yaml)."""
KILLED = "launcher: killed"
"""The start of the line ``stop`` prints for a child it had to SIGKILL."""
STOP_ORDER = ("hybrid_controller",)
"""Stopped first, alone: the controller brakes the drives before anything it depends on goes away."""


STACKS_SHOWN = 6000
"""Characters of a killed node's thread stacks the launcher prints."""


def child_pids(pid: int) -> list[int]:
    """The processes ``pid`` started (the controller's control process, control/isolated.py), from /proc."""
    try:
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except FileNotFoundError:
        return []


@dataclass(frozen=True)
class NodeCommand:
    """One node: the ``mobmanip_ros.nodes`` module of its console script and its ROS arguments."""

    name: str
    ros_args: tuple[str, ...] = ()

    def argv(self, parent: int) -> list[str]:
        """The child's command line: the console script's ``main`` under the executable's own name, after asking
        for SIGTERM when ``parent`` dies (and leaving at once if it already has) and under the normal scheduler
        whatever the launcher's (its start-up must not run at a real-time priority; the node sets its own); a
        SIGINT before the node takes its signals over (during its imports) ends it quietly: nothing is open yet."""
        code = (f"import ctypes, os, signal, sys; "
                f"ctypes.CDLL('libc.so.6').prctl({PR_SET_PDEATHSIG}, signal.SIGTERM); "
                f"os.getppid() == {parent} or sys.exit(1); "
                f"os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0)); "
                f"signal.signal(signal.SIGINT, lambda *_: os._exit(0)); "
                f"sys.argv[0] = {self.name!r}; from mobmanip_ros.nodes.{self.name} import main; main()")
        return [sys.executable, "-c", code, *(["--ros-args", *self.ros_args] if self.ros_args else [])]


@dataclass
class Exited:
    name: str
    returncode: int


@dataclass
class NodeProcesses:
    """Children started from ``commands`` with ``env``; their output goes to ``log_dir`` (one file per node) or,
    when it is None, to this process's stderr, each child's ``error:`` line kept in ``errors`` instead."""

    commands: Sequence[NodeCommand]
    env: dict[str, str] | None = None
    log_dir: str | None = None
    interrupt: bool = True
    """A SIGINT/SIGTERM while in use raises KeyboardInterrupt (a tool's or test's body stops at once); False: it
    only sets ``stop_requested``, for a body that calls into rclpy, where an exception raised between two
    bytecodes can leave rclpy's objects half made (a Future without its fields, reported at exit)."""
    stop_requested: bool = False
    children: dict[str, subprocess.Popen] = field(default_factory=dict)

    errors: dict[str, str] = field(default_factory=dict)
    _relays: list[threading.Thread] = field(default_factory=list)

    def start(self) -> None:
        for command in self.commands:
            out = open(os.path.join(self.log_dir, f"{command.name}.log"), "wb") if self.log_dir else subprocess.PIPE
            # A session of its own: a terminal's Ctrl-C reaches the launcher alone, which stops the nodes in order.
            try:
                child = subprocess.Popen(command.argv(os.getpid()), env=self.env, stdout=out,
                                         stderr=subprocess.STDOUT, start_new_session=True)
            finally:
                if out is not subprocess.PIPE:
                    out.close()         # the child has its own copy of the descriptor
            self.children[command.name] = child
            if out is subprocess.PIPE:
                relay = threading.Thread(target=self._relay, args=(command.name, child.stdout), daemon=True)
                relay.start()
                self._relays.append(relay)

    def _relay(self, name: str, stream) -> None:
        """A child's output to our stderr as it comes, except its ``error:`` line, kept for ``errors``."""
        for raw in stream:
            line = raw.decode(errors="replace")
            if line.startswith("error: "):
                self.errors[name] = line.rstrip()
            else:
                sys.stderr.write(line)
                sys.stderr.flush()

    def dead(self) -> list[Exited]:
        """The children that have exited, with their exit codes."""
        return [Exited(name, p.returncode) for name, p in self.children.items() if p.poll() is not None]

    def pids(self) -> dict[str, int]:
        return {name: p.pid for name, p in self.children.items()}

    def stop(self, timeout: float = 3.0) -> list[Exited]:
        """SIGINT the children, the controller first (waited for: it idles the drives while the buses still have
        their other ends), then the rest together; SIGKILL what outlives ``timeout``."""
        first = [n for n in STOP_ORDER[:1] if n in self.children]
        for group in (first, [n for n in self.children if n not in first]):
            live = [(n, self.children[n]) for n in group if self.children[n].poll() is None]
            for _name, child in live:
                child.send_signal(signal.SIGINT)
            deadline = time.monotonic() + timeout
            for name, child in live:
                try:
                    child.wait(max(deadline - time.monotonic(), 0.0))
                except subprocess.TimeoutExpired:
                    child.kill()
                    child.wait()
                    print(f"{KILLED}: {name} had not exited {timeout} s after SIGINT{self._stacks(name)}",
                          file=sys.stderr, flush=True)
        for relay in self._relays:
            relay.join(timeout=1.0)
        return self.dead()

    def _stacks(self, name: str) -> str:
        """What the node's log says after its thread stacks were dumped (ros/spin.py, SLOW_STOP_REPORT): where
        its shutdown waited. Empty without a log file or a dump."""
        if not self.log_dir:
            return ""
        try:
            text = Path(self.log_dir, f"{name}.log").read_text(errors="replace")
        except OSError:
            return ""
        dump = re.search(r"(Current t|T)hread 0x", text)
        return "; its threads then:\n" + text[dump.start():][-STACKS_SHOWN:] if dump else ""

    def __enter__(self) -> NodeProcesses:
        self._previous = {s: signal.signal(s, self._forward) for s in (signal.SIGINT, signal.SIGTERM)}
        self.start()
        return self

    def _forward(self, signum: int, _frame: object) -> None:
        self.stop_requested = True
        if self.interrupt:
            raise KeyboardInterrupt(f"signal {signum}")

    def __exit__(self, *exc: object) -> None:
        try:
            self.stop()
        finally:
            for s, handler in self._previous.items():
                signal.signal(s, handler)


def wait_while_alive(processes: NodeProcesses, seconds: float, period: float = 0.05) -> list[Exited]:
    """Sleep ``seconds`` unless a child dies first; the dead ones (empty if none died)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if dead := processes.dead():
            return dead
        time.sleep(period)
    return []


def stack_commands(params_files: Sequence[str] = (), overrides: Mapping[str, object] | None = None,
                   per_node: Mapping[str, Mapping[str, object]] | None = None,
                   nodes: Sequence[str] = STACK, stack_params: Sequence[str] = STACK_PARAMS,
                   namespace: str = "") -> list[NodeCommand]:
    """The simulated robot as processes: each node with its config/<node>.yaml, then the package's
    ``stack_params``, then ``params_files`` and ``overrides`` (every node) and ``per_node`` overrides, in that
    order (later wins); under ``namespace`` (e.g. "/robot1") when given."""
    commands = []
    for name in nodes:
        files = ([str(config_file(NODE_CONFIGS[name]))] if name in NODE_CONFIGS else []) + \
            [str(config_file(f)) for f in stack_params] + list(params_files)
        args = ["-r", f"__ns:={namespace}"] if namespace else []
        args += [a for f in files for a in ("--params-file", f)]
        for key, value in {**(overrides or {}), **((per_node or {}).get(name, {}))}.items():
            args += ["-p", f"{key}:={_ros_value(value)}"]
        commands.append(NodeCommand(name, tuple(args)))
    return commands


def _ros_value(value: object) -> str:
    """A value as ``-p name:=value`` reads it (YAML)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_ros_value(v) for v in value) + "]"
    if isinstance(value, str):
        return value or "''"
    return repr(value) if isinstance(value, float) else str(value)


_stacks = itertools.count()


def unique_stack_channels() -> dict[str, str]:
    """Cross-process CAN channels of this stack alone (two stacks on one machine, or one after another in a
    process, must not share a bus)."""
    n = next(_stacks)
    return {"wheel_bus_channel": f"wheels_{os.getpid()}_{n}", "arm_bus_channel": f"arm_{os.getpid()}_{n}"}


def run_until_signal(commands: Sequence[NodeCommand], ros_args: Sequence[str] = ()) -> int:
    """Run ``commands`` until SIGINT/SIGTERM (exit code 0) or until a child dies or a managed node cannot be
    activated (named on stderr, the others stopped safely, exit code 2). ``ros_args`` (a namespace remap, say)
    apply to the launcher's own lifecycle client as to the nodes."""
    from mobmanip_ros.ros.activation import MANAGED, ActivationError, ServiceCaller, activate_in_order

    names = [c.name for c in commands]
    try:
        with NodeProcesses(commands, interrupt=False) as processes, \
                ServiceCaller(["launcher", "--ros-args", *ros_args] if ros_args else None, "launcher") as caller:
            def check() -> None:
                if processes.stop_requested:
                    raise ActivationError("stopped by a signal")
                if processes.dead():
                    raise ActivationError("a node died")
            try:
                activate_in_order(caller.call, [n for n in MANAGED if n in names], check=check)
            except ActivationError as exc:
                if processes.stop_requested:
                    return 0                 # the children are stopped on the way out
                if not processes.dead():
                    print(f"error: {exc}", file=sys.stderr, flush=True)
                    return 2
            while not (dead := processes.dead()):
                if processes.stop_requested:
                    return 0
                time.sleep(0.1)
            processes.stop()
        # After the others' shutdown output: one line per node that failed, its own reason if it gave one.
        for d in dead:
            print(processes.errors.get(d.name) or f"error: {d.name} died (exit code {d.returncode}); the other nodes "
                  "were stopped", file=sys.stderr, flush=True)
        return 2
    except KeyboardInterrupt:
        return 0
