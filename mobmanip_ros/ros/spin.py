"""Run one or more nodes in one process until SIGINT/SIGTERM: the body of every executable's ``main``.

Start-up failures (unknown arguments, a missing or malformed params file, a refused parameter, a bad config
file, a CAN interface or channel that cannot be opened by a managed node's start-up transitions,
``ros.managed.bring_up``) end the process with exit code 2 and one
``error: ...`` line on stderr. SIGINT and SIGTERM are handled here, not by rclpy: the first one ends the spin
loop, the nodes are destroyed newest first while the context is still valid (so the controller's
``destroy_node`` brakes the drives on its open buses and no receive thread publishes into a dead context),
then rclpy shuts down and the exit code is 0. A second signal during that shutdown kills the process.
"""
from __future__ import annotations

import faulthandler
import gc
import re
import signal
import sys
from collections.abc import Callable, Sequence
from types import FrameType

import can
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from mobmanip_ros.control.realtime import demotion, use_fifo
from mobmanip_ros.core.errors import ConfigError
from mobmanip_ros.ros import diagnostics
from mobmanip_ros.ros.managed import bring_up
from mobmanip_ros.ros.parameters import REALTIME_SPEC
from mobmanip_ros.ros.rclpy_internals import RCLError, UnknownROSArgsError

STARTUP_ERRORS = (ValueError, OSError, can.CanError, RCLError, UnknownROSArgsError)
"""Raised by rclpy.init (arguments, params files), by ``declare`` and the config loaders (ConfigError, a
ValueError), and by python-can (unknown interface, absent channel): one ``error:`` line and exit code 2."""
STOP_POLL = 0.05
"""s: longest the spin loop waits before it looks at a stop request (timers usually wake it sooner)."""
SCHEDULING_REPORT_PERIOD = 1.0
"""s between two reports of the process's scheduling on /diagnostics."""
SLOW_STOP_REPORT = 2.0
"""s after a stop signal when a process still shutting down prints every thread's Python stack to stderr (the
launcher kills it at 3 s; the stacks say where it waited)."""
_RCL_LOCATION = re.compile(r", at \S+:\d+")


def with_params_file(argv: Sequence[str], params_file: str) -> list[str]:
    """``argv`` with ``--params-file params_file`` first, so the user's own ROS arguments override it.

    The ``--`` closes that ROS section: a stray word of the user's stays a non-ROS argument, refused as such."""
    argv = list(argv)
    return argv[:1] + ["--ros-args", "--params-file", params_file, "--"] + argv[1:]


class StopSignals:
    """While active, SIGINT and SIGTERM set ``requested``; a second signal gets its default action (kill)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Callable[[int, FrameType | None], object] | int | None] = {}

    def __enter__(self) -> StopSignals:
        self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        self.requested = True
        signal.signal(signum, signal.SIG_DFL)

    def __exit__(self, *exc: object) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)


def describe(exc: BaseException, node: str | None = None) -> str:
    """One line naming the cause of a start-up failure (and the node that was starting, if known)."""
    if isinstance(exc, UnknownROSArgsError):
        text = f"unknown ROS argument(s) {exc}"
    elif isinstance(exc, RCLError):
        text = f"cannot initialise ROS: {_RCL_LOCATION.sub('', str(exc))}"
    elif isinstance(exc, ConfigError):
        text = str(exc)
    elif isinstance(exc, ValueError):
        text = str(exc)
    else:
        text = f"{type(exc).__name__}: {exc}"
    text = " ".join(text.split())
    return text if node is None or text.startswith(f"{node}:") else f"{node}: {text}"


def destroy(executor: EventsExecutor, nodes: Sequence[Node]) -> None:
    """Stop the executor, destroy ``nodes`` newest first, then shut rclpy down (in that order, see above)."""
    executor.shutdown()
    try:
        for node in reversed(nodes):
            node.destroy_node()
    finally:
        rclpy.try_shutdown()


def schedule(nodes: Sequence[Node]) -> None:
    """The process's scheduling from its nodes' ``realtime_priority`` (the highest, if they differ): logged once
    (a refusal as a warning with its remedy) and reported on /diagnostics (``report_scheduling``)."""
    wanted = [n.get_parameter(REALTIME_SPEC.name).value for n in nodes if n.has_parameter(REALTIME_SPEC.name)]
    if not any(wanted):
        return
    in_effect, what = use_fifo(max(wanted))
    if in_effect:
        nodes[0].get_logger().info(f"scheduling: {what}")
    else:
        nodes[0].get_logger().warning(f"scheduling: {what}")
    report_scheduling(nodes[0], max(wanted), in_effect, what)


def report_scheduling(node: Node, priority: int, in_effect: bool, what: str) -> None:
    """``<node>: scheduling`` on /diagnostics every ``SCHEDULING_REPORT_PERIOD`` s: OK with SCHED_FIFO in effect,
    WARN with the refusal and its remedy, ERROR (and one error line) once a runaway thread made the process leave
    SCHED_FIFO, so a robot that lost its real-time priority shows it on the aggregator, not only in a log."""
    publisher = diagnostics.publisher(node)
    logged_demotion = False

    def publish() -> None:
        nonlocal logged_demotion
        level, policy, message = ((diagnostics.OK, "SCHED_FIFO", what) if in_effect
                                  else (diagnostics.WARN, "SCHED_OTHER", what))
        if demotion():      # a runaway thread: the process left SCHED_FIFO (control/realtime.py)
            level, policy, message = diagnostics.ERROR, "SCHED_OTHER", demotion()
            if not logged_demotion:
                node.get_logger().error(f"scheduling: {message}")
                logged_demotion = True
        publisher.publish(diagnostics.array(node.get_clock().now().to_msg(), diagnostics.status(
            diagnostics.task_name(node, "scheduling"), level, message, policy=policy, wanted_priority=priority)))
    publish()
    node.create_timer(SCHEDULING_REPORT_PERIOD, publish)


def spin_nodes(args: Sequence[str] | None, *factories: Callable[[], Node]) -> int:
    """Init rclpy with ``args`` (default ``sys.argv``), build the nodes, spin until a stop signal; exit code.

    Must run in the main thread (it installs the signal handlers)."""
    argv = list(sys.argv if args is None else args)
    faulthandler.enable()       # a crash (SIGSEGV, SIGABRT) leaves every thread's Python stack in the log
    with StopSignals() as stop:
        try:
            extra = remove_ros_args(argv)[1:]
            if extra:
                raise ConfigError(f"unexpected argument(s) {' '.join(extra)}: node options go after --ros-args")
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except STARTUP_ERRORS as exc:
            print(f"error: {describe(exc)}", file=sys.stderr)
            return 2
        # rclpy's events executor: measured here it halves the executor's cost per callback (a 250 Hz timer
        # publishing six JointStates: 31 % of a core with SingleThreadedExecutor, 13 % with it); with the five
        # nodes as processes at 100 Hz, 77 % of a core in all against 91-108 %.
        executor = EventsExecutor()
        nodes: list[Node] = []
        failure = None
        try:
            for factory in factories:
                if stop.requested:
                    break
                try:
                    nodes.append(factory())
                except STARTUP_ERRORS as exc:
                    failure = describe(exc, getattr(factory, "NODE_NAME", None))
                    break
                executor.add_node(nodes[-1])
            if failure is None and nodes:
                failure = bring_up(nodes)
            if failure is None and nodes:
                # Every object of the start-up (modules, models, messages' type support) out of the collector's
                # sight: a full collection then scans only what the run allocates, a pause of well under a
                # millisecond instead of the tens of ms that showed up as late control cycles.
                gc.collect()
                gc.freeze()
                schedule(nodes)
            # spin_once in a loop, never EventsExecutor.spin(): in this rclpy that busy-loops at 100 % of a core,
            # which under SCHED_FIFO (realtime_priority) would take the core from everything else.
            while failure is None and not stop.requested and executor.context.ok():
                executor.spin_once(timeout_sec=STOP_POLL)
        except ExternalShutdownException:
            pass
        finally:
            faulthandler.dump_traceback_later(SLOW_STOP_REPORT)
            destroy(executor, nodes)
            faulthandler.cancel_dump_traceback_later()
    if failure is not None:
        print(f"error: {failure}", file=sys.stderr)
        return 2
    return 0
