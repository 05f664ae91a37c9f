"""An object run in a child process that makes no middleware call: calls and events over a local socket.

Why: a Python process that is also a DDS participant can be held up by the middleware for 240-390 ms when
another participant joins (docs/safety.md): a blocking Fast-DDS write holds the GIL, and every thread of the
process waits, the CAN receive thread too. The real-time loop therefore runs in a process of its own that
imports no ROS; the node beside it keeps the ROS surface and talks to it here.

``IsolatedObject.start(factory, ...)`` spawns ``python -m mobmanip_ros.control.isolated``, which imports
``factory`` ("module:attribute"), builds the object with the arguments and an ``emit(kind, *args)`` callable,
and then serves, in order:

* ``call(name, *args, timeout=...)``: runs the method, returns its result or raises what it raised (pickled).
  The call carries its deadline: one that reaches the child after it is refused there, so a call the parent
  gave up on never takes effect later. Sending waits at most until the deadline too.
* ``cast(name, *args)``: runs it with no answer; never waits (dropped and counted, ``casts_dropped``, when
  the child is not reading). What a cast raises comes back as a ``log`` event.
* events the object emits reach ``on_event(kind, args)`` on the parent's reader thread. The child never waits
  for the parent: an event that does not fit in the socket's buffer is dropped and counted (``dropped()``).

The child ends when the parent closes its end or dies (end of file on the socket, the kernel's doing), and on
SIGTERM once the call it is running returns: each time it calls the object's ``close()`` first, which is
where the controller stops the motors. SIGINT is ignored (a terminal's Ctrl-C reaches the whole process
group; the parent leads the shutdown). Messages are pickles: both ends are this package, on one machine, over
a socketpair nobody else holds. Deadlines are ``time.monotonic()``, one clock for every process of a machine.
"""
from __future__ import annotations

import errno
import importlib
import itertools
import os
import pickle
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

MAX_MESSAGE = 1 << 16
"""Largest message either end reads (a diagnostics report is about 3 kB)."""
START_TIMEOUT = 60.0
"""s the parent waits for the child's imports and build (about 1 s here; a Jetson core is half as fast)."""
PACKAGE_ROOT = str(Path(__file__).resolve().parents[2])
"""Where this package was imported from: the child imports the same copy (it runs with ``-P``)."""
EventHandler = Callable[[str, tuple], None]


class IsolatedProcessError(OSError):
    """The child process is gone, or did not answer in time (an OSError: a lifecycle transition's failure)."""


class IsolatedObject:
    """The parent's handle on an object served by a child process (see the module's docstring)."""

    def __init__(self, on_event: EventHandler, on_exit: Callable[[str], None], kill_after: float | None = None
                 ) -> None:
        """``kill_after``: s a child may leave a call unanswered, with nothing heard from it since, before the
        next call kills it (None: never). Until then, calls after a timed-out one fail at once."""
        self._on_event, self._on_exit, self.kill_after = on_event, on_exit, kill_after
        self.unanswered_since: float | None = None   # a call timed out then, and nothing was heard since
        self._killed = ""
        self._sock: socket.socket | None = None
        self.process: subprocess.Popen | None = None
        self._ids = itertools.count()
        self._pending: dict[int, list] = {}
        self._send_lock, self._pending_lock = threading.Lock(), threading.Lock()
        self._reader: threading.Thread | None = None
        self.closing = False
        self.ended = False                  # the child's end of the socket closed: it exited, or is exiting
        self.casts_dropped = 0

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process else None

    def start(self, factory: str, *args: Any, **kwargs: Any) -> None:
        """Spawn the child and build the object there; raises what the build raised, or IsolatedProcessError."""
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (PACKAGE_ROOT, os.environ.get("PYTHONPATH"))
                                                           if p)}
        try:
            self.process = subprocess.Popen([sys.executable, "-P", "-m", __name__, str(theirs.fileno())],
                                            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, env=env)
        finally:
            theirs.close()
        self._sock = ours
        self._reader = threading.Thread(target=self._read, name="isolated reader", daemon=True)
        self._reader.start()
        self.call("__build__", factory, args, kwargs, timeout=START_TIMEOUT)

    def call(self, name: str, *args: Any, timeout: float = 5.0) -> Any:
        """The method's result; raises what it raised in the child, or IsolatedProcessError (at once while the
        child has not answered since a call timed out; killing it after ``kill_after``)."""
        self._refuse_if_unresponsive(name)
        call_id, deadline = next(self._ids), time.monotonic() + timeout
        slot: list = [threading.Event(), None, None]
        with self._pending_lock:
            self._pending[call_id] = slot
        try:
            self._send(("call", call_id, deadline, name, args), deadline)
            if not slot[0].wait(max(deadline - time.monotonic(), 0.0)):
                if self.unanswered_since is None:
                    self.unanswered_since = time.monotonic() - timeout
                raise IsolatedProcessError(f"{name}: no answer from process {self.pid} within {timeout} s")
        finally:
            with self._pending_lock:
                self._pending.pop(call_id, None)
        if slot[2] is not None:
            raise slot[2]
        return slot[1]

    def _refuse_if_unresponsive(self, name: str) -> None:
        since = self.unanswered_since
        if since is None or self.ended:
            return
        silent = time.monotonic() - since
        if self.kill_after is not None and silent > self.kill_after and self.process is not None:
            self._killed = f"killed: it had not answered for {silent:.1f} s"
            self.process.kill()
            raise IsolatedProcessError(f"{name}: process {self.pid} {self._killed}")
        raise IsolatedProcessError(f"{name}: process {self.pid} has not answered for {silent:.1f} s")

    def cast(self, name: str, *args: Any) -> None:
        """Run the method with no answer; dropped (and counted) when the child's socket is full."""
        if not self._send(("cast", name, args), None):
            self.casts_dropped += 1

    def dropped(self, timeout: float = 1.0) -> int:
        """Events the child dropped because this end did not read them in time."""
        return self.call("__dropped__", timeout=timeout)

    def _send(self, message: tuple, deadline: float | None) -> bool:
        """Send, waiting at most until ``deadline`` (None: not at all); False if it did not fit in time."""
        if self._sock is None or self.ended:
            raise IsolatedProcessError(f"the isolated process {self.pid} is not running")
        data = pickle.dumps(message, pickle.HIGHEST_PROTOCOL)
        with self._send_lock:
            while True:
                try:
                    self._sock.send(data, socket.MSG_DONTWAIT)
                    return True
                except BlockingIOError:
                    wait = -1.0 if deadline is None else deadline - time.monotonic()
                    if wait <= 0.0:
                        if deadline is None:
                            return False
                        raise IsolatedProcessError(f"process {self.pid} takes no message: {message[3]} not "
                                                   "sent in time") from None
                    select.select([], [self._sock], [], wait)
                except OSError as exc:
                    raise IsolatedProcessError(f"the isolated process {self.pid} is gone: {exc}") from exc

    def _read(self) -> None:
        try:
            while (data := self._receive()) is not None:
                self.unanswered_since = None          # it is alive: calls may wait for it again
                try:
                    self._dispatch(pickle.loads(data))
                except Exception:  # noqa: BLE001 - one bad message or handler must not end the reading
                    print(f"isolated reader: {traceback.format_exc()}", file=sys.stderr, flush=True)
        finally:
            self.ended = True
            self._fail_pending()
            if not self.closing:
                self._on_exit(self._exit_description())

    def _receive(self) -> bytes | None:
        """The next message, or None at the end. A child that exits with messages of ours unread makes the
        kernel report ECONNRESET once, ahead of what it sent before it exited: that is read on."""
        while True:
            try:
                return self._sock.recv(MAX_MESSAGE) or None
            except ConnectionResetError:
                continue
            except OSError:
                return None

    def _dispatch(self, message: tuple) -> None:
        kind, *rest = message
        if kind == "event":
            self._on_event(*rest)
            return
        call_id, value, error = rest
        with self._pending_lock:
            slot = self._pending.pop(call_id, None)     # answered: no end of the child can fail it now
        if slot is not None:
            slot[1], slot[2] = value, error
            slot[0].set()

    def _exit_description(self) -> str:
        try:
            code = self.process.wait(timeout=5.0) if self.process else None
        except subprocess.TimeoutExpired:
            return f"the isolated process {self.pid} closed its connection and has not exited"
        killed = f" ({self._killed})" if self._killed else ""
        return f"the isolated process {self.pid} exited with code {code}{killed}"

    def _fail_pending(self) -> None:
        with self._pending_lock:
            for slot in self._pending.values():
                slot[2] = IsolatedProcessError(f"the isolated process {self.pid} ended during the call")
                slot[0].set()
            self._pending.clear()

    def close(self, timeout: float) -> int | None:
        """End the child (it runs the object's ``close()`` first) and wait ``timeout`` s, then kill it.
        Returns its exit code."""
        self.closing = True
        if self._sock is not None:
            try:
                self._sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        if self.process is None:
            return None
        try:
            code = self.process.wait(timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            code = self.process.wait()
        if self._reader is not None:
            self._reader.join(1.0)
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        return code


class _Server:
    """The child's side: builds the object, serves calls and casts in order, emits its events."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.target: Any = None
        self.dropped = 0

    def emit(self, kind: str, *args: Any) -> None:
        try:
            self.sock.send(pickle.dumps(("event", kind, args), pickle.HIGHEST_PROTOCOL), socket.MSG_DONTWAIT)
        except BlockingIOError:
            self.dropped += 1
        except OSError:
            pass                     # the parent is gone: the serve loop sees the end of file

    def _reply(self, call_id: int, value: Any, error: BaseException | None) -> None:
        try:
            data = pickle.dumps(("reply", call_id, value, error), pickle.HIGHEST_PROTOCOL)
            if len(data) > MAX_MESSAGE:
                raise ValueError(f"an answer of {len(data)} bytes (at most {MAX_MESSAGE})")
        except Exception as exc:  # noqa: BLE001 - an answer that cannot go still answers
            data = pickle.dumps(("reply", call_id, None, IsolatedProcessError(f"{error or value!r:.200}: {exc}")))
        try:
            self.sock.send(data)
        except OSError as exc:
            if exc.errno == errno.EMSGSIZE:
                self.sock.send(pickle.dumps(("reply", call_id, None, IsolatedProcessError(str(exc)))))

    def _run(self, name: str, args: tuple) -> Any:
        if name == "__build__":
            factory, build_args, build_kwargs = args
            module, attribute = factory.split(":")
            self.target = getattr(importlib.import_module(module), attribute)(*build_args, emit=self.emit,
                                                                              **build_kwargs)
            return None
        if name == "__dropped__":
            return self.dropped
        if name.startswith("_"):
            raise AttributeError(f"{name}: not a public method")
        return getattr(self.target, name)(*args)

    def serve(self) -> None:
        while data := self.sock.recv(MAX_MESSAGE):
            kind, *rest = pickle.loads(data)
            if kind == "call":
                call_id, deadline, name, args = rest
                if time.monotonic() > deadline:       # the parent gave up on it: it must not act now
                    self._reply(call_id, None, IsolatedProcessError(f"{name}: came after its deadline"))
                    continue
                try:
                    self._reply(call_id, self._run(name, args), None)
                except Exception as exc:  # noqa: BLE001 - the caller gets it
                    self._reply(call_id, None, exc)
            else:
                name, args = rest
                try:
                    self._run(name, args)
                except Exception as exc:  # noqa: BLE001 - reported, the server carries on
                    self.emit("log", "error", f"{name} failed: {exc!r}")

    def close(self) -> None:
        close = getattr(self.target, "close", None)
        if close is not None:
            close()

    def end_after_this_call(self, _signum: int, _frame: object) -> None:
        """SIGTERM: no more calls (the serve loop then reads an end of file); the one running finishes."""
        try:
            self.sock.shutdown(socket.SHUT_RD)
        except OSError:
            pass


def main(fd: int) -> None:
    server = _Server(socket.socket(fileno=fd))
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, server.end_after_this_call)
    code = 0
    try:
        try:
            server.serve()
        except OSError:
            pass
        finally:
            server.close()
    except BaseException as exc:  # noqa: BLE001 - said, and the exit code says it
        print(f"isolated process: close failed: {exc!r}", file=sys.stderr, flush=True)
        code = 1
    os._exit(code)        # no interpreter teardown: the object's threads are daemons that may hold locks


if __name__ == "__main__":
    main(int(sys.argv[1]))
