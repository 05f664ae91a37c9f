"""SIGINT/SIGTERM: ``sim`` exits 0 with no traceback, and the controller brakes the drives on the way out."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from mobmanip_ros.hardware.protocol import AxisState, CanSimpleCodec
from mobmanip_ros.nodes.hybrid_controller import HybridControllerNode
from mobmanip_ros.ros.graph import unique_channels
from mobmanip_ros.ros.launcher import KILLED
from mobmanip_ros.ros.spin import spin_nodes

pytestmark = pytest.mark.live

ROOT = Path(__file__).resolve().parents[1]
SIGNALS = [signal.SIGINT] * 3 + [signal.SIGTERM]
"""Three SIGINTs to catch a shutdown race (3 s after the start: during the nodes' start-up or activation), one
SIGTERM."""
DOMAIN = str(90 + os.getpid() % 30)


@dataclass
class Stop:
    signal: signal.Signals
    returncode: int | None      # None: still running 30 s after the signal
    seconds: float              # from the signal to the exit
    stderr: str


def stop_sim(signum: signal.Signals) -> Stop:
    """Start ``sim``, give it 3 s to come up, send ``signum`` and time the exit."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "ROS_DOMAIN_ID": DOMAIN, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    with tempfile.TemporaryFile("w+") as err:   # a file, not a pipe: the sim's log cannot fill it and block
        sim = subprocess.Popen([sys.executable, "-m", "mobmanip_ros.nodes.sim"], env=env, stdout=subprocess.DEVNULL,
                               stderr=err)
        time.sleep(3.0)
        assert sim.poll() is None, "sim exited before the signal"
        t0 = time.monotonic()
        sim.send_signal(signum)
        try:
            sim.wait(timeout=30)
        except subprocess.TimeoutExpired:
            sim.kill()
            sim.wait()
            returncode = None
        else:
            returncode = sim.returncode
        seconds = time.monotonic() - t0
        err.seek(0)
        return Stop(signum, returncode, seconds, err.read())


@pytest.fixture(scope="module")
def stops() -> list[Stop]:
    return [stop_sim(s) for s in SIGNALS]


def test_sim_exits_0_without_traceback_on_sigint_and_sigterm(stops: list[Stop]) -> None:
    for stop in stops:
        assert stop.returncode == 0, f"{stop.signal.name}: exit code {stop.returncode}\n{stop.stderr[-3000:]}"
        assert "Traceback" not in stop.stderr, f"{stop.signal.name}:\n{stop.stderr[-3000:]}"


def test_every_node_of_sim_ends_on_the_signal_without_being_killed(stops: list[Stop]) -> None:
    """The launcher SIGKILLs a child that outlives its stop timeout and says so: none may need it. (How long
    the exit takes depends on the machine's load: the figures are in the message, not in the assert.)"""
    seconds = [round(stop.seconds, 2) for stop in stops]
    for stop in stops:
        assert KILLED not in stop.stderr, f"exit times {seconds} s; {stop.signal.name}:\n{stop.stderr[-4000:]}"


def test_sigint_brakes_every_drive_through_spin_nodes(robot_layout, monkeypatch: pytest.MonkeyPatch) -> None:
    """In process: spin_nodes runs the controller, SIGINT arrives, every drive's last axis state is IDLE."""
    channels = unique_channels()
    listeners = {bus: can.Bus(interface="virtual", channel=channels[key])
                 for bus, key in (("wheels", "wheel_bus_channel"), ("arm", "arm_bus_channel"))}

    def unhandled(signum: int, _frame: object) -> None:
        raise AssertionError("spin_nodes left SIGINT to the previous handler")

    def controller() -> HybridControllerNode:
        node = HybridControllerNode()
        threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT)).start()
        return node

    monkeypatch.setenv("ROS_DOMAIN_ID", DOMAIN)
    previous = signal.signal(signal.SIGINT, unhandled)
    try:
        argv = ["hybrid_controller", "--ros-args", *(a for k, v in channels.items() for a in ("-p", f"{k}:={v}"))]
        assert spin_nodes(argv, controller) == 0
        assert signal.getsignal(signal.SIGINT) is unhandled
    finally:
        signal.signal(signal.SIGINT, previous)
    codec = CanSimpleCodec()
    for bus, listener in listeners.items():
        frames = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            frames.append((msg.arbitration_id, bytes(msg.data)))
        listener.shutdown()
        for drive in (d for d in robot_layout.drives if d.bus == bus):
            idle_id, idle = codec.encode_axis_state(drive.node_id, AxisState.IDLE)
            states = [data for can_id, data in frames if can_id == idle_id]
            assert states and states[-1] == idle, f"{drive.joint}: last axis-state frames {states[-3:]}"
