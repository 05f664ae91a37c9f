"""control/isolated.py: an object served by a child process; calls, casts and events, and every way it ends.

The ends matter for the motors: the controller's loop runs this way, and its ``close()`` is the stop. So the
child must run it when the parent closes it, when the parent dies (SIGKILL: only the kernel's end of file is
left) and on SIGTERM, and the parent must hear when the child dies.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

from mobmanip_ros.control.isolated import IsolatedObject, IsolatedProcessError

HERE = Path(__file__).parent
FACTORY = "isolated_target:Target"


@pytest.fixture(autouse=True)
def importable(monkeypatch: pytest.MonkeyPatch) -> None:
    """The child finds test/isolated_target.py."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))


class Events:
    def __init__(self) -> None:
        self.received: list[tuple[str, tuple]] = []
        self.exits: list[str] = []
        self.changed = threading.Condition()

    def on_event(self, kind: str, args: tuple) -> None:
        with self.changed:
            self.received.append((kind, args))
            self.changed.notify_all()

    def on_exit(self, description: str) -> None:
        with self.changed:
            self.exits.append(description)
            self.changed.notify_all()

    def wait(self, predicate, timeout: float = 10.0) -> bool:
        with self.changed:
            return self.changed.wait_for(predicate, timeout)


def started(tmp_path: Path, events: Events) -> IsolatedObject:
    served = IsolatedObject(events.on_event, events.on_exit)
    served.start(FACTORY, str(tmp_path / "closed"))
    return served


def wait_gone(pid: int, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.02)
    return False


def test_calls_casts_and_events_cross_the_process_boundary(tmp_path: Path) -> None:
    events = Events()
    served = started(tmp_path, events)
    try:
        assert served.call("pid") == served.pid != os.getpid()
        assert served.call("add", 2, 40) == 42
        with pytest.raises(ValueError, match="not this one"):
            served.call("refuse", "not this one")
        served.cast("store", 7)                          # no answer, but in order with the next call
        assert served.call("stored") == 7
        served.cast("refuse", "cast refused")            # what a cast raises comes back as a log event
        served.cast("shout", 50)
        assert events.wait(lambda: len([e for e in events.received if e[0] == "number"]) == 50)
        assert [args for kind, args in events.received if kind == "number"] == [(i,) for i in range(50)]
        assert ("log", ("error", "refuse failed: ValueError('cast refused')")) in events.received
        with pytest.raises(AttributeError):
            served.call("_private")
    finally:
        assert served.close(5.0) == 0
    assert (tmp_path / "closed").read_text() == "closed"
    assert events.exits == []                            # an asked-for end is not reported as a death


def test_a_child_that_dies_is_reported_and_its_calls_fail(tmp_path: Path) -> None:
    events = Events()
    served = started(tmp_path, events)
    with pytest.raises(IsolatedProcessError):
        served.call("die")
    assert events.wait(lambda: events.exits)
    assert events.exits == [f"the isolated process {served.pid} exited with code 3"]
    with pytest.raises(IsolatedProcessError):
        served.call("add", 1, 2)
    served.close(1.0)


def test_sigterm_runs_close_first(tmp_path: Path) -> None:
    events = Events()
    served = started(tmp_path, events)
    os.kill(served.pid, signal.SIGTERM)
    assert events.wait(lambda: events.exits)
    assert (tmp_path / "closed").read_text() == "closed"
    assert events.exits == [f"the isolated process {served.pid} exited with code 0"]
    served.close(1.0)


def test_sigint_is_left_to_the_parent(tmp_path: Path) -> None:
    """A terminal's Ctrl-C reaches the whole process group: the child waits for its parent's word."""
    events = Events()
    served = started(tmp_path, events)
    try:
        os.kill(served.pid, signal.SIGINT)
        assert served.call("add", 1, 1) == 2
        assert not (tmp_path / "closed").exists()
    finally:
        served.close(5.0)


def test_a_killed_parent_leaves_a_child_that_closes_and_exits(tmp_path: Path) -> None:
    """SIGKILL of the parent: no code of it runs, yet the child hears the end of file and runs close()."""
    parent = subprocess.Popen([sys.executable, "-c", textwrap.dedent(f"""
        import os, time
        from mobmanip_ros.control.isolated import IsolatedObject
        served = IsolatedObject(lambda *a: None, lambda *a: None)
        served.start({FACTORY!r}, {str(tmp_path / "closed")!r})
        print(served.pid, flush=True)
        time.sleep(60)
        """)], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        assert not (tmp_path / "closed").exists()
        parent.kill()
        parent.wait(5.0)
        assert wait_gone(child)
        assert (tmp_path / "closed").read_text() == "closed"
    finally:
        parent.kill()
        parent.stdout.close()


def test_a_failing_build_raises_its_error_in_the_parent(tmp_path: Path) -> None:
    served = IsolatedObject(lambda *a: None, lambda *a: None)
    with pytest.raises(ModuleNotFoundError):
        served.start("no_such_module:Thing")
    pid = served.pid
    served.close(5.0)
    assert wait_gone(pid)
