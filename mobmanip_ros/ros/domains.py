"""A ROS domain ID no other graph on this machine is using, held until released.

Two test sessions (or a test session and a benchmark) on one machine each compose graphs on loopback; if they
pick the same ROS_DOMAIN_ID their nodes join one graph and a goal sent by one reaches the other's robot.
A domain is reserved by an exclusive ``flock`` on a file named after it in the temporary directory: the
kernel drops the lock when the holder exits, even on SIGKILL, so a crashed session never leaks a domain.
"""
from __future__ import annotations

import fcntl
import os
import tempfile

FIRST, LAST = 10, 199
"""Domain IDs handed out: below 10 is left to people's own graphs; Fast DDS's ports stay valid up to 232."""


class DomainReservation:
    """``with DomainReservation() as domain_id: ...``: the lowest free domain from a per-process start."""

    def __init__(self) -> None:
        self.domain_id: int | None = None
        self._fd: int | None = None

    def acquire(self) -> int:
        folder = os.path.join(tempfile.gettempdir(), "mobmanip_ros_domains")
        os.makedirs(folder, exist_ok=True)
        span = LAST - FIRST + 1
        start = os.getpid() % span      # sessions started together begin their search apart
        for k in range(span):
            domain = FIRST + (start + k) % span
            fd = os.open(os.path.join(folder, f"{domain}.lock"), os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            self._fd, self.domain_id = fd, domain
            return domain
        raise RuntimeError(f"every ROS domain from {FIRST} to {LAST} is in use on this machine")

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)      # closing the descriptor drops the lock
            self._fd = None

    def __enter__(self) -> int:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
