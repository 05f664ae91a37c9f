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


def until(predicate, timeout: float = 10.0) -> bool:
    """Poll ``predicate`` (for state no event announces)."""
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.01)
    return True


def started(tmp_path: Path, events: Events) -> IsolatedObject:
    served = IsolatedObject(events.on_event, events.on_exit)
    served.start(FACTORY, str(tmp_path / "closed"))
    return served


def wait_gone(pid: int, timeout: float = 10.0) -> bool:
    """The process has exited (a zombie nobody reaped has: an orphan's reaper may be slow or absent)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            if open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0] in ("Z", "X"):
                return True
        except FileNotFoundError:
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
        code = served.close(5.0)
    assert code == 0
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


def test_a_call_the_parent_gave_up_on_never_takes_effect(tmp_path: Path) -> None:
    """An arming request that timed out (the child busy) must not arm the drives when the child gets to it."""
    events = Events()
    served = started(tmp_path, events)
    try:
        served.cast("slow", 1.0)
        with pytest.raises(IsolatedProcessError, match="no answer"):
            served.call("arm", timeout=0.2)
        assert until(lambda: served.unanswered_since is None)     # heard again (its refusal of "arm")
        assert served.call("is_armed", timeout=5.0) is False
        assert served.call("add", 1, 2) == 3                 # and the child serves on
    finally:
        served.close(5.0)


def test_casts_never_wait_for_a_child_that_does_not_read(tmp_path: Path) -> None:
    events = Events()
    served = started(tmp_path, events)
    try:
        served.cast("slow", 3.0)
        for i in range(2000):
            served.cast("store", i)
        assert ("slow done", ()) not in events.received      # the casts did not wait for the child to read
        assert served.casts_dropped > 0                      # what did not fit was dropped and counted
        with pytest.raises(IsolatedProcessError):            # a call waits at most its timeout, sending too
            served.call("add", 1, 2, timeout=0.2)
    finally:
        served.close(5.0)


def test_the_reader_survives_a_handler_that_raises(tmp_path: Path) -> None:
    calls = []

    def on_event(kind: str, args: tuple) -> None:
        calls.append(args)
        raise RuntimeError("a handler's bug")
    served = IsolatedObject(on_event, lambda _d: None)
    served.start(FACTORY, str(tmp_path / "closed"))
    try:
        served.cast("shout", 3)
        assert served.call("add", 2, 2) == 4
        deadline = time.monotonic() + 5.0
        while len(calls) < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert calls == [(0,), (1,), (2,)]
        assert served.dropped() == 0
    finally:
        served.close(5.0)


def test_sigterm_during_a_call_lets_it_finish_then_closes(tmp_path: Path) -> None:
    events = Events()
    served = started(tmp_path, events)
    result: list = []
    caller = threading.Thread(target=lambda: result.append(served.call("slow", 0.5, timeout=5.0)))
    caller.start()
    assert events.wait(lambda: ("slow started", ()) in events.received)   # a call not yet read is not run
    os.kill(served.pid, signal.SIGTERM)
    caller.join(5.0)
    assert result == ["done"]
    assert events.wait(lambda: events.exits)
    assert (tmp_path / "closed").read_text() == "closed"
    served.close(1.0)


def test_a_stopped_child_is_refused_at_once_then_killed_and_reported(tmp_path: Path) -> None:
    """A child that does not answer (SIGSTOP: hung): the first call waits its timeout, the next ones fail at
    once instead of blocking the caller again, and past ``kill_after`` the next call kills it; its end is
    reported as such. An answer in between (SIGCONT) makes it trusted again."""
    events = Events()
    served = IsolatedObject(events.on_event, events.on_exit, kill_after=1.0)
    served.start(FACTORY, str(tmp_path / "closed"))
    try:
        os.kill(served.pid, signal.SIGSTOP)
        with pytest.raises(IsolatedProcessError, match="no answer"):
            served.call("add", 1, 1, timeout=0.2)
        with pytest.raises(IsolatedProcessError, match="has not answered"):
            served.call("add", 1, 1, timeout=30.0)          # at once, not after 30 s
        os.kill(served.pid, signal.SIGCONT)
        assert until(lambda: served.unanswered_since is None)     # its late answer arrived
        assert served.call("add", 2, 2) == 4
        os.kill(served.pid, signal.SIGSTOP)
        with pytest.raises(IsolatedProcessError, match="no answer"):
            served.call("add", 1, 1, timeout=1.1)
        with pytest.raises(IsolatedProcessError, match="killed"):
            served.call("add", 1, 1)
        assert events.wait(lambda: events.exits)
        assert events.exits == [f"the isolated process {served.pid} exited with code -9 (killed: it had not "
                                f"answered for {events.exits[0].split('for ')[1]}"]
    finally:
        served.close(5.0)
