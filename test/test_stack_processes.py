"""The stack as separate OS processes over the cross-process CAN bus, observed from a probe in this process:
a goal reached against ground truth, SIGINT leaves the drives safe and no process behind, and a killed
controller or fake hardware leaves the rest safe and reporting it (issue 11, item 6)."""
from __future__ import annotations

import os
import re
import signal
import threading
import time

import numpy as np
import pinocchio as pin
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool
from test_diagnostics_names import groups
from test_realtime import permitted, policies

from mobmanip_ros.hardware.bus import drain, open_bus
from mobmanip_ros.hardware.protocol import AxisState, MessageId, arbitration_id
from mobmanip_ros.hardware.unix_can import UnixCanBus
from mobmanip_ros.nodes.hybrid_controller import SPECS
from mobmanip_ros.resources import config_file
from mobmanip_ros.ros import conversions, diagnostics
from mobmanip_ros.ros.activation import MANAGED, activate_in_order, lifecycle_state, reactivate
from mobmanip_ros.ros.conversions import planar_pose
from mobmanip_ros.ros.graph import RosGraph
from mobmanip_ros.ros.launcher import NodeProcesses, child_pids, stack_commands, unique_stack_channels

pytestmark = pytest.mark.live

TRUTH_TCP, TRUTH_ODOM, STATUS, DIAG = ("/fake_hardware/ground_truth/tcp_pose", "/fake_hardware/ground_truth/odom",
                                       "/whole_body/status", "/diagnostics")
TRACKING = "/hybrid_controller/tracking"


def stack(g: RosGraph, log_dir: str, channels: dict[str, str] | None = None) -> NodeProcesses:
    channels = channels or unique_stack_channels()
    commands = stack_commands(overrides={"can_interface": "unix", **channels})
    for topic, kind in ((TRUTH_TCP, PoseStamped), (TRUTH_ODOM, Odometry), (STATUS, DiagnosticArray),
                        (DIAG, DiagnosticArray), ("/effort_command", JointState), (TRACKING, Bool)):
        g.probe.record(topic, kind)
    return NodeProcesses(commands, {**os.environ, "ROS_DOMAIN_ID": str(g.domain_id)}, log_dir)


def status_of(g: RosGraph, name: str, since: float = 0.0):
    for t, arr in reversed(g.probe.messages[DIAG]):
        if t < since:
            return None
        for s in arr.status:
            if s.name == name:
                return s
    return None


def plant_status(g: RosGraph, since: float = 0.0):
    return status_of(g, "fake_hardware: plant", since)


def statuses(g: RosGraph) -> str:
    """The latest status of each diagnostic task: what a failed wait shows about the stack's state."""
    latest = {}
    for _, arr in g.probe.messages[DIAG]:
        for s in arr.status:
            latest[s.name] = s
    return "\n".join(f"{name}: {s.message} {[(v.key, v.value) for v in s.values]}" for name, s in latest.items())


def log_tails(processes: NodeProcesses, lines: int = 4) -> str:
    """The last lines each node logged: what a failed wait shows about why."""
    tails = []
    for name in processes.pids():
        path = os.path.join(processes.log_dir, f"{name}.log")
        text = open(path, errors="replace").read().splitlines() if os.path.exists(path) else []
        tails.append(f"--- {name}:\n" + "\n".join(text[-lines:]))
    return "\n".join(tails)


def wait_tracking(g: RosGraph, processes: NodeProcesses) -> None:
    """Activate the managed nodes in order, as the launcher does, then wait until the controller tracks. A
    stall of this VM at start-up (seen: ~250 ms with every process idle) trips the drives' 100 ms watchdog,
    which latches a fault as on a real drive and deactivates the controller; the test then recovers the way
    an operator would, once, by activating it again, and says so."""
    def check() -> None:
        assert not processes.dead(), f"a node died: {processes.dead()}\n{log_tails(processes)}"
    activate_in_order(g.probe.call, MANAGED, check=check)
    recovered = []

    def ready() -> bool:
        check()
        s = status_of(g, "hybrid_controller: control loop")
        if s is not None and diagnostics.value(s, "mode") == "fault" and not recovered:
            recovered.append(s.message)
            print(f"start-up fault, activated again once: {s.message[:120]}")
            reactivate(g.probe.call, "/hybrid_controller")
            return False
        return s is not None and diagnostics.value(s, "mode") == "active" and g.probe.latest(TRUTH_TCP) is not None
    try:
        g.wait_for(ready, 40.0, "the controller tracking")
    except AssertionError as e:
        s = status_of(g, "hybrid_controller: control loop")
        seen = {topic: len(g.probe.messages[topic]) for topic in (DIAG, TRUTH_TCP, STATUS)}
        raise AssertionError(f"{e}; controller status {s.message if s else None!r}; messages seen {seen}\n"
                             f"{log_tails(processes)}") from None


class AxisStateRequests:
    """Counts the Set_Axis_State frames asking for ``state`` on the stack's two unix buses.

    The buses filter at the sender, so only Set_Axis_State frames reach this normal-priority thread beside a FIFO
    stack: a backlog of them fits the socket even when the thread falls far behind, ``close`` reads what still
    waits, and a lost frame (``rx_overflows``) fails the count instead of making it short."""

    def __init__(self, channels: dict[str, str], state: AxisState = AxisState.CLOSED_LOOP_CONTROL) -> None:
        self.count, self.state = 0, state
        self.per_bus = {"wheels": 0, "arm": 0}
        self._buses = [open_bus("unix", channels[k], 1e6, message_ids=(MessageId.SET_AXIS_STATE,))
                       for k in ("wheel_bus_channel", "arm_bus_channel")]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._take_waiting()
            time.sleep(0.005)

    def _take_waiting(self) -> None:
        for name, bus in zip(self.per_bus, self._buses, strict=True):
            for msg in drain(bus, limit=1_000_000):
                asked = len(msg.data) >= 4 and int.from_bytes(msg.data[:4], "little") == self.state
                self.count += asked
                self.per_bus[name] += asked

    def close(self) -> int:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._take_waiting()
        lost = sum(bus.rx_overflows for bus in self._buses)
        for bus in self._buses:
            bus.shutdown()
        assert lost == 0, f"the request counter lost {lost} frames: its count would be short"
        return self.count


class TorqueFrames:
    """The stamps of the controller's torque commands to the first arm drive.

    The bus filters at the sender on that one id, 250 frames/s: the socket holds over a second of them, so
    this normal-priority thread beside a FIFO stack may fall behind without losing any (an earlier listener
    that took every frame on the bus lost most of them), ``close`` reads what still waits, and a lost frame
    fails the count. The stamps are the sender's, so late reading counts the same."""

    def __init__(self, channel: str) -> None:
        self.stamps: list[float] = []
        self._bus = UnixCanBus(channel, can_filters=[{"can_id": arbitration_id(0, MessageId.SET_INPUT_TORQUE),
                                                      "can_mask": 0x7FF, "extended": False}])
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._bus.recv(0.05)
            if msg is not None:
                self.stamps.append(msg.timestamp)

    def between(self, t0: float, t1: float) -> int:
        return sum(t0 <= t < t1 for t in self.stamps)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.stamps += [msg.timestamp for msg in drain(self._bus, limit=1_000_000)]
        lost = self._bus.rx_overflows
        self._bus.shutdown()
        assert lost == 0, f"the torque counter lost {lost} frames: its count would be short"


def control_process(pid: int) -> int:
    """The pid of the controller node's control process (its only child)."""
    [child] = child_pids(pid)
    return child


DDS_LIBRARIES = re.compile(r"lib(fastrtps|fastdds|rcl|rmw)\w*\.so")


def kill_until_unpowered(g: RosGraph, pid: int, timeout: float) -> float:
    """SIGKILL ``pid`` and wait until the fake hardware reports every drive unpowered; the kill's instant."""
    os.kill(pid, signal.SIGKILL)
    t0 = time.monotonic()
    g.wait_for(lambda: (s := plant_status(g, t0 + 0.15)) is not None
               and diagnostics.value(s, "drives_powered") == "0", timeout, "every drive unpowered")
    return t0


def true_tcp(g: RosGraph) -> np.ndarray:
    return conversions.se3_from_pose(g.probe.latest(TRUTH_TCP).pose).translation


def alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().split()[2]
    except FileNotFoundError:
        return False
    return state not in ("Z", "X")


def platform_speed(odom: Odometry) -> float:
    """m/s of the platform (ground truth)."""
    return float(np.hypot(odom.twist.twist.linear.x, odom.twist.twist.linear.y))


DRIVING = 0.2
"""m/s: the platform is driving (its stop is judged from the speed it had)."""
GOAL_TRIES = 15
"""Goals sent, 1 s apart, before the planner reports one taken. A writer that sees the planner's reader may
publish before that reader has matched the writer in turn, and DDS drops such a sample: the goal is lost.
Beside the FIFO stack the normal-priority planner is starved on this 2-core machine (47-132 of its 250 Hz,
gaps up to 0.5 s), and its discovery with it: in one run three goals 2 s apart were all lost."""


def send_goal(g: RosGraph, offset) -> np.ndarray:
    """The goal ``offset`` from the true TCP, sent until the planner's status says it moves towards one."""
    tcp = conversions.se3_from_pose(g.probe.latest(TRUTH_TCP).pose)
    goal = tcp.translation + np.asarray(offset, float)
    publisher = g.probe.create_publisher(PoseStamped, "/whole_body/goal", 10)
    g.wait_for(lambda: publisher.get_subscription_count() > 0, 5.0, "the planner subscribed to the goal")
    for attempt in range(GOAL_TRIES):
        sent = time.monotonic()
        publisher.publish(conversions.pose_stamped("odom", g.probe.get_clock().now().to_msg(),
                                                   pin.SE3(tcp.rotation, goal)))

        def taken(sent: float = sent) -> bool:
            return any(diagnostics.value(m.status[0], "state") in ("moving", "reached")
                       for m in g.probe.since(STATUS, sent))
        try:
            g.wait_for(taken, 1.0, "the planner to take the goal")
            if attempt:
                print(f"send_goal: taken at send {attempt + 1} of {GOAL_TRIES}")
            return goal
        except AssertionError:
            continue
    raise AssertionError(f"the planner took none of {GOAL_TRIES} goals\n{statuses(g)}")


def test_a_goal_is_reached_and_sigint_leaves_drives_safe_and_no_process(tmp_path) -> None:
    """Also: the control loop runs in a child of the controller node that maps no middleware library, and it
    keeps commanding the drives while the node's own process is stopped for a second (before the split, the
    loop stopped with it: the drives' watchdog tripped and the controller latched a fault)."""
    channels = unique_stack_channels()
    with RosGraph([]) as g:
        processes = stack(g, str(tmp_path), channels)
        with processes:
            wait_tracking(g, processes)
            node = processes.pids()["hybrid_controller"]
            loop = control_process(node)
            assert DDS_LIBRARIES.search(open(f"/proc/{node}/maps").read()), "the check sees the node's DDS"
            assert not DDS_LIBRARIES.search(open(f"/proc/{loop}/maps").read())
            torques = TorqueFrames(channels["arm_bus_channel"])
            try:
                time.sleep(0.2)
                t0 = time.time()
                os.kill(node, signal.SIGSTOP)
                time.sleep(1.0)
                os.kill(node, signal.SIGCONT)
                t1 = time.time()
            finally:
                os.kill(node, signal.SIGCONT)
                torques.close()
            sent = torques.between(t0, t1)
            print(f"torque commands while the controller node was stopped for {t1 - t0:.2f} s: {sent}")
            assert sent >= 0.5 * 250.0 * (t1 - t0), "the control process stopped with its node"
            resumed = time.monotonic()

            def tracking_again() -> bool:
                s = status_of(g, "hybrid_controller: control loop", resumed)
                tracking = g.probe.latest(TRACKING)
                return (s is not None and diagnostics.value(s, "mode") == "active"
                        and diagnostics.value(s, "events_dropped") == "0" and tracking is not None and tracking.data)
            g.wait_for(tracking_again, 5.0, "the controller tracking, on its topic too, with no event lost")
            if permitted():
                wanted = {name: yaml.safe_load(config_file("stack.yaml").read_text())[f"/**/{name}"]["ros__parameters"]
                          ["realtime_priority"] for name in processes.pids()}
                expected = {n: {(os.SCHED_FIFO, p), (os.SCHED_FIFO, p + 1)} if p else {(os.SCHED_OTHER, 0)}
                            for n, p in wanted.items()}        # p + 1: each FIFO process's runaway guard
                assert {n: policies(pid) for n, pid in processes.pids().items()} == expected
                # Each real-time process says so on /diagnostics, in one aggregator group.
                reports = {n: status_of(g, f"{n}: scheduling") for n, p in wanted.items() if p}
                assert {n: s and diagnostics.value(s, "policy") for n, s in reports.items()} == \
                    dict.fromkeys(reports, "SCHED_FIFO")
                assert all(len(groups(s.name)) == 1 for s in reports.values()), list(reports)
            goal = send_goal(g, [0.3, 0.1, -0.05])

            def reached() -> bool:
                arr = g.probe.latest(STATUS)
                return arr is not None and diagnostics.value(arr.status[0], "state") == "reached"
            try:
                g.wait_for(reached, 40.0, "the goal reached")
            except AssertionError as exc:
                raise AssertionError(f"{exc}\n{statuses(g)}\n{log_tails(processes, 30)}") from None
            time.sleep(1.5)
            error = float(np.linalg.norm(true_tcp(g) - goal))
            print(f"processes: TCP error against ground truth {1e3 * error:.2f} mm")
            assert error < 0.005
            pids = processes.pids()
            # SIGINT the controller as the launcher does first: its shutdown idles every drive.
            os.kill(pids["hybrid_controller"], signal.SIGINT)
            t0 = time.monotonic()
            g.wait_for(lambda: (s := plant_status(g, t0)) is not None
                       and diagnostics.value(s, "drives_powered") == "0", 2.0,
                       "every drive unpowered after the controller's SIGINT")
            g.wait_for(lambda: any(d.name == "hybrid_controller" for d in processes.dead()), 3.0, "the controller out")
        exited = {e.name: e.returncode for e in processes.dead()}
        # A crash leaves its stacks (faulthandler) in the log.
        assert exited == dict.fromkeys(pids, 0), f"{exited}\n{log_tails(processes, 40)}"
        assert not any(alive(pid) for pid in [*pids.values(), loop])
        for name in pids:
            assert "Traceback" not in (tmp_path / f"{name}.log").read_text(), name


def test_a_killed_controller_node_leaves_its_control_process_to_stop_the_drives_and_a_restart_arms_nothing(
        tmp_path) -> None:
    """SIGKILL of the node mid-motion: no code of it runs, but its control process hears the end of file, stops
    the drives as a shutdown does (arm on its brakes, wheels ramped, every axis IDLE) and exits. The controller
    started again (as a supervisor would respawn it) configures itself and stays inactive with the drives idle,
    however fresh its inputs; only activating it re-arms them."""
    channels = unique_stack_channels()
    with RosGraph([]) as g:
        processes = stack(g, str(tmp_path), channels)
        with processes:
            wait_tracking(g, processes)
            send_goal(g, [1.0, 0.0, 0.0])
            time.sleep(2.0)
            node = processes.pids()["hybrid_controller"]
            loop = control_process(node)
            idled = AxisStateRequests(channels, AxisState.IDLE)
            t0 = kill_until_unpowered(g, node, 4.0)
            g.wait_for(lambda: not alive(loop), 5.0, "the control process out after its stop")
            # Its own stop, not the drives' watchdog (which idles them with no frame on the bus).
            assert idled.close() >= 10, "the control process sent no IDLE request after its node died"
            assert [d.name for d in processes.dead()] == ["hybrid_controller"]
            (tmp_path / "restart").mkdir()
            [command] = [c for c in processes.commands if c.name == "hybrid_controller"]
            # What the new controller asks the drives for, on both buses (the drives' own state proves nothing:
            # their watchdog errors are latched and would refuse closed loop anyway).
            requests = AxisStateRequests(channels)
            with NodeProcesses([command], processes.env, str(tmp_path / "restart")) as restarted:
                g.wait_for(lambda: (s := status_of(g, "hybrid_controller: control loop", t0 + 0.5)) is not None
                           and diagnostics.value(s, "lifecycle") == "inactive", 20.0, "the new controller inactive")
                t_up = time.monotonic()
                time.sleep(2.0)
                assert not restarted.dead()
                powered = {diagnostics.value(s, "drives_powered") for t, arr in g.probe.messages[DIAG] if t > t_up
                           for s in arr.status if s.name == "fake_hardware: plant"}
                assert powered == {"0"}, f"a restarted controller armed drives: {powered}"
                assert lifecycle_state(g.probe.call, "/hybrid_controller") == "inactive"
                asked = requests.count
                assert asked == 0, f"{asked} closed-loop requests from a controller that was not activated"
                activate_in_order(g.probe.call, ["/hybrid_controller"])
                g.wait_for(lambda: (s := plant_status(g, time.monotonic() - 0.3)) is not None
                           and diagnostics.value(s, "drives_powered") == "10", 5.0, "every drive armed on activate")
                assert requests.close() >= 10, \
                    f"the counter sees the requests activate sends (one per drive): {requests.per_bus}"


def test_a_killed_control_process_is_a_fault_of_its_node_and_the_drives_stop_by_their_watchdog(tmp_path) -> None:
    """SIGKILL of the control process: nothing commands the drives; their 100 ms watchdog idles them (and
    platform_guard ramps the wheels). The node stays up, reports the fault with the exit and deactivates."""
    with RosGraph([]) as g:
        processes = stack(g, str(tmp_path))
        with processes:
            wait_tracking(g, processes)
            node = processes.pids()["hybrid_controller"]
            loop = control_process(node)
            t0 = kill_until_unpowered(g, loop, 2.0)

            def reported() -> bool:
                s = status_of(g, "hybrid_controller: control loop", t0)
                return (s is not None and s.level == diagnostics.ERROR and "exited with code -9" in s.message
                        and diagnostics.value(s, "lifecycle") == "inactive")
            g.wait_for(reported, 3.0, "the node reporting the fault, deactivated")
            assert processes.dead() == [] and alive(node)


def test_a_killed_fake_hardware_is_reported_stale_and_nothing_unsafe_is_commanded(tmp_path) -> None:
    """Also the launcher's report of a dead node (a test of its own before, on a stack of its own)."""
    with RosGraph([]) as g:
        processes = stack(g, str(tmp_path))
        with processes:
            wait_tracking(g, processes)
            os.kill(processes.pids()["fake_hardware"], signal.SIGKILL)
            t0 = time.monotonic()

            def reported() -> bool:
                controller = status_of(g, "hybrid_controller: control loop", t0 + 0.3)
                arm = status_of(g, "arm_joint_state: CAN arm", t0 + 0.3)
                wheels = status_of(g, "wheel_odometry: CAN wheels", t0 + 0.3)
                return (controller is not None and diagnostics.value(controller, "mode") in ("brake", "fault")
                        and arm is not None and arm.level == diagnostics.STALE
                        and wheels is not None and wheels.level == diagnostics.STALE)
            g.wait_for(reported, 3.0, "the controller braking and the state nodes STALE")
            def later() -> list:
                return [m.effort for t, m in g.probe.messages["/effort_command"] if t > t0 + 0.3]
            g.wait_for(lambda: len(later()) >= 5, 3.0, "commands after the drives are gone")
            assert np.all(np.array(later()) == 0.0), "no torque once the drives are gone"
            # The launcher names the dead node and how it died.
            assert [(d.name, d.returncode) for d in processes.dead()] == [("fake_hardware", -signal.SIGKILL)]


def test_sigint_of_the_controller_while_driving_stops_the_platform(tmp_path, robot_config) -> None:
    """Before: its shutdown idled the wheels and the platform coasted 0.42 m from 0.38 m/s."""
    with RosGraph([]) as g:
        processes = stack(g, str(tmp_path))
        with processes:
            wait_tracking(g, processes)
            send_goal(g, [2.5, 0.0, 0.0])
            # Driving, however long this machine takes to get there (before: a fixed 4 s, which at times found
            # the platform still at 0.04 m/s, or accelerating past the speed the bound was computed from). Not
            # 0.3 m/s as before: beside the FIFO stack (130-145 % of a core now) the normal-priority planner gets
            # 47-132 of its 250 Hz on this 2-core machine, and the platform then peaked at 0.22-0.30 m/s (3 of 9
            # runs timed out). The bound below is computed from the speed measured, so any speed tests the stop.
            g.wait_for(lambda: platform_speed(g.probe.latest(TRUTH_ODOM)) > DRIVING, 15.0, "the platform driving")
            t0 = time.monotonic()
            os.kill(processes.pids()["hybrid_controller"], signal.SIGINT)
            g.wait_for(lambda: any(d.name == "hybrid_controller" for d in processes.dead()), 5.0, "controller out")
            time.sleep(0.5)
            after = [m for t, m in g.probe.messages[TRUTH_ODOM] if t >= t0]
            poses = [planar_pose(m)[:2] for m in after]
            distance = float(np.linalg.norm(poses[-1] - poses[0]))
            speed = max(platform_speed(m) for m in after)      # the stop starts from the fastest it still went
            deceleration = next(p.default for p in SPECS if p.name == "wheel_stop_deceleration")
            rim = deceleration * robot_config.platform.wheel_radius
            bound = 1.5 * (speed**2 / (2 * rim) + speed * 0.05)
            print(f"SIGINT while driving at {speed:.2f} m/s: stopped in {distance:.3f} m (bound {bound:.3f} m)")
            assert speed > 0.5 * DRIVING, "the platform was not moving"     # the starved planner's speed wavers
            assert distance < bound
