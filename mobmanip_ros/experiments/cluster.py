"""The evaluations of ``tune`` and the runs of ``experiments`` on an existing Dask cluster (offline tools only:
no node imports this, and Dask is an optional extra, ``pip install mobmanip_ros[cluster]``).

``ClusterWorkers(address)`` has the local pool's interface (``runner.Workers``): ``pool.submit(fn, *args)``
returns a future, results are taken in the order submitted, so a seeded swarm takes the same path and every
table is the same, bit for bit, on either. A task lost with its worker (killed, its machine gone) is run again
by the scheduler on another; one that raised is retried ``RETRIES`` times.

Every worker must run the client's code on the client's configuration: at connection, each worker's
``identity()`` (package version, SHA-256 of the package's sources and of config/) is compared with the
client's, and every task checks it again where it runs (a worker that joins later), so mismatched code is
refused with the difference named, never run.
"""
from __future__ import annotations

import hashlib
from collections.abc import Callable
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

from mobmanip_ros.resources import PACKAGE, share_directory

CONNECT_TIMEOUT = 3.0
"""s to reach the scheduler before giving up."""
RETRIES = 2
"""Runs of a task that raised, beyond the first (a lost worker's tasks are rescheduled without counting)."""


class ClusterError(RuntimeError):
    """The cluster cannot be used: unreachable, or a worker runs other code or configuration."""


@lru_cache(maxsize=1)
def identity() -> tuple[str, str, str]:
    """(package version, SHA-256 of the package's .py sources, SHA-256 of config/) of this process."""
    try:
        version = metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        version = "source tree"
    return version, _digest(Path(__file__).resolve().parent.parent, "*.py"), _digest(share_directory() / "config", "*")


def _digest(folder: Path, pattern: str) -> str:
    sha = hashlib.sha256()
    for path in sorted(p for p in folder.rglob(pattern) if p.is_file() and "__pycache__" not in p.parts):
        sha.update(path.relative_to(folder).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return sha.hexdigest()


def mismatch(expected: tuple[str, str, str], found: tuple[str, str, str]) -> str:
    """What differs between two identities ('' if nothing)."""
    names = ("package version", "package sources (SHA-256)", "config/ (SHA-256)")
    return "; ".join(f"{n} {b[:12]} where the client has {a[:12]}" for n, a, b in zip(names, expected, found,
                                                                                       strict=True) if a != b)


def run_checked(expected: tuple[str, str, str], fn: Callable[..., Any], *args: Any) -> Any:
    """``fn(*args)`` on a worker, refused there if the worker's identity is not the client's."""
    difference = mismatch(expected, identity())
    if difference:
        raise ClusterError(f"this worker runs other code than the client: {difference}")
    return fn(*args)


class _CheckedExecutor:
    """``submit(fn, *args)`` as a concurrent.futures executor has it, each task checked where it runs."""

    def __init__(self, client: Any) -> None:
        self._client = client

    def submit(self, fn: Callable[..., Any], *args: Any) -> Any:
        return self._client.submit(run_checked, identity(), fn, *args, pure=False, retries=RETRIES)


class ClusterWorkers:
    """``runner.Workers`` on the Dask scheduler at ``address`` (progress comes by finished task: ``progress`` is
    None). ``ClusterError`` if the scheduler cannot be reached within ``CONNECT_TIMEOUT`` or if a worker's
    identity differs from this process's."""

    progress = None

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client
        except ImportError as exc:
            raise ClusterError("--scheduler needs Dask: pip install 'mobmanip_ros[cluster]' "
                               "(dask[distributed])") from exc
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise ClusterError(f"cannot reach the Dask scheduler at {address} within {CONNECT_TIMEOUT:g} s: "
                               f"{exc}") from exc
        try:
            self.jobs = self._checked_workers(client)
        except BaseException:
            client.close()
            raise
        self.address, self._client = address, client
        self.pool = _CheckedExecutor(client)

    @staticmethod
    def _checked_workers(client: Any) -> int:
        """The number of worker threads, each worker's identity checked."""
        found = client.run(identity)
        if not found:
            raise ClusterError("the Dask cluster has no worker")
        wrong = {w: mismatch(identity(), tuple(i)) for w, i in found.items()}
        wrong = {w: d for w, d in wrong.items() if d}
        if wrong:
            raise ClusterError("refused: workers running other code than this client (install the same "
                               "mobmanip_ros on every machine): "
                               + "; ".join(f"{w}: {d}" for w, d in sorted(wrong.items())))
        return sum(client.nthreads().values())

    def __enter__(self) -> ClusterWorkers:
        return self

    def __exit__(self, *exc: object) -> None:
        self._client.close()
