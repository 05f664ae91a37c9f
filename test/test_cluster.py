"""tune and experiments on a real Dask cluster on loopback (a ``dask scheduler`` and ``dask worker`` processes):
the same results as the local pool bit for bit, a worker killed mid-generation, an unreachable scheduler, and a
worker running other code (issue 22)."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.needs_ros   # its workers import the tuner, pinocchio's models with it
distributed = pytest.importorskip("distributed", reason="Dask is the tools' optional cluster extra (pip install "
                                  "'.[cluster]'); rosdep has no key for it, so a rosdep install may lack it")

ROOT = Path(__file__).resolve().parent.parent
SWARM = ["smc", "--particles", "4", "--iterations", "2", "--train", "1", "--held-out", "1", "--duration", "1.5"]
"""A small PSO: 4 particles x 2 generations (12 candidates) on one 1.5 s training path."""
EXPERIMENT = ["feedforward", "--short", "0.02", "--nominal", "--quiet"]


def tool(module: str, *args: str, expect: int = 0, env: dict | None = None) -> subprocess.CompletedProcess:
    done = subprocess.run([sys.executable, "-m", f"mobmanip_ros.tools.{module}", *args], capture_output=True,
                          text=True, timeout=300, env=env)
    assert done.returncode == expect, done.stderr[-3000:]
    return done


class Cluster:
    """A scheduler and ``workers`` worker processes (one thread each, no nanny: a killed worker stays dead)."""

    def __init__(self, folder: Path, workers: int, pythonpath: str | None = None) -> None:
        self.folder, self.processes = folder, []
        file = folder / "scheduler.json"
        self.scheduler = self._start(["scheduler", "--scheduler-file", str(file), "--host", "127.0.0.1", "--port",
                                      "0", "--dashboard-address", ":0", "--no-show"])
        deadline = time.monotonic() + 60.0
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        self.address = json.loads(file.read_text())["address"]
        self.workers = [self.add_worker(pythonpath) for _ in range(workers)]
        self.wait_for_workers(workers)

    def _start(self, args: list[str], pythonpath: str | None = None) -> subprocess.Popen:
        env = {**os.environ, **({"PYTHONPATH": pythonpath} if pythonpath else {})}
        process = subprocess.Popen([shutil.which("dask"), *args], env=env, stdout=subprocess.DEVNULL,
                                   stderr=open(self.folder / f"log{len(self.processes)}", "w"))
        self.processes.append(process)
        return process

    def add_worker(self, pythonpath: str | None = None) -> subprocess.Popen:
        return self._start(["worker", self.address, "--nthreads", "1", "--no-nanny", "--host", "127.0.0.1",
                            "--dashboard-address", ":0"], pythonpath)

    def client(self):
        return distributed.Client(self.address, timeout=30, set_as_default=False)

    def wait_for_workers(self, n: int) -> None:
        with self.client() as client:
            client.wait_for_workers(n, timeout=120)

    def close(self) -> None:
        for p in reversed(self.processes):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in self.processes:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path, 2)
    yield c
    c.close()


@pytest.fixture(scope="module")
def local_swarm(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("local")
    tool("tune", *SWARM, "-o", str(out))
    return out


def same_swarm(a: Path, b: Path) -> None:
    """Every candidate's J and metrics and the tuned file (its header: training and held-out J), byte for byte."""
    for name in ("tune_smc.csv", "tuned_smc.yaml"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name


def test_a_swarm_on_the_cluster_takes_the_local_pools_path_bit_for_bit(cluster, local_swarm, tmp_path) -> None:
    tool("tune", *SWARM, "-o", str(tmp_path / "cluster"), "--scheduler", cluster.address)
    same_swarm(local_swarm, tmp_path / "cluster")


def test_experiments_on_the_cluster_write_the_local_tables(cluster, tmp_path) -> None:
    tool("experiments", *EXPERIMENT, "-o", str(tmp_path / "local"))
    tool("experiments", *EXPERIMENT, "-o", str(tmp_path / "cluster"), "--scheduler", cluster.address)
    table = [(tmp_path / run / "feedforward.csv").read_text() for run in ("local", "cluster")]
    assert table[0] == table[1] and "\nHybrid," in table[0]


def test_a_worker_killed_mid_generation_changes_nothing(cluster, local_swarm, tmp_path) -> None:
    run = subprocess.Popen([sys.executable, "-m", "mobmanip_ros.tools.tune", *SWARM, "-o", str(tmp_path / "cluster"),
                            "--scheduler", cluster.address], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    with cluster.client() as client:
        deadline, processing = time.monotonic() + 120.0, {}
        while time.monotonic() < deadline and not any((processing := client.processing()).values()):
            time.sleep(0.05)
        busy = next(address for address, tasks in processing.items() if tasks)     # the snapshot that had one
        pid = client.run(os.getpid, workers=[busy])[busy]
    os.kill(pid, signal.SIGKILL)
    out, err = run.communicate(timeout=300)
    assert run.returncode == 0, err[-3000:]
    assert any(p.pid == pid and p.wait(10) == -signal.SIGKILL for p in cluster.workers)
    same_swarm(local_swarm, tmp_path / "cluster")


def test_an_unreachable_scheduler_is_one_error_line_and_exit_2_within_seconds(tmp_path) -> None:
    start = time.monotonic()
    done = tool("tune", *SWARM, "-o", str(tmp_path), "--scheduler", "tcp://127.0.0.1:9", expect=2)
    assert time.monotonic() - start < 20.0
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: cannot reach the Dask scheduler at tcp://127.0.0.1:9"), lines
    assert not (tmp_path / "tuned_smc.yaml").exists()


def test_a_worker_running_other_code_is_refused_with_the_difference(tmp_path) -> None:
    copy = tmp_path / "other"
    shutil.copytree(ROOT / "mobmanip_ros", copy / "mobmanip_ros", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "config", copy / "config")
    with open(copy / "config" / "robot.yaml", "a") as f:
        f.write("# another robot's tuning\n")
    cluster = Cluster(tmp_path, 1)
    try:
        cluster.add_worker(pythonpath=str(copy))
        cluster.wait_for_workers(2)
        done = tool("tune", *SWARM, "-o", str(tmp_path / "out"), "--scheduler", cluster.address, expect=2)
    finally:
        cluster.close()
    assert "error: refused: workers running other code than this client" in done.stderr
    assert "config/ (SHA-256)" in done.stderr and "package sources" not in done.stderr
    assert not (tmp_path / "out" / "tuned_smc.yaml").exists()
