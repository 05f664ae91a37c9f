"""Domain reservation: two sessions on one machine never share a ROS domain; a killed one leaks nothing.
A graph changes nothing in the process's environment."""
from __future__ import annotations

import os
import subprocess
import sys

import pytest

from mobmanip_ros.ros.domains import DomainReservation
from mobmanip_ros.ros.graph import RosGraph

pytestmark = pytest.mark.live

HOLD = """
import sys, time
from mobmanip_ros.ros.domains import DomainReservation
r = DomainReservation()
print(r.acquire(), flush=True)
time.sleep(60)
"""


def test_reservations_are_distinct_within_a_process_and_freed_on_release() -> None:
    first, second = DomainReservation(), DomainReservation()
    a, b = first.acquire(), second.acquire()
    assert a != b
    first.release()
    third = DomainReservation()
    assert third.acquire() == a, "a released domain is free again (the search starts at the same place)"
    second.release()
    third.release()


def test_another_process_holds_its_domain_until_it_is_killed() -> None:
    holder = subprocess.Popen([sys.executable, "-c", HOLD], stdout=subprocess.PIPE, text=True)
    try:
        held = int(holder.stdout.readline())
        mine = [DomainReservation() for _ in range(3)]
        assert held not in [r.acquire() for r in mine]
        for r in mine:
            r.release()
    finally:
        holder.kill()
        holder.wait()
    # The lock went with the process: the domain can be taken (here by taking every one searched before it).
    taken: list[DomainReservation] = []
    try:
        while True:
            taken.append(DomainReservation())
            if taken[-1].acquire() == held:
                break
    finally:
        for r in taken:
            r.release()


@pytest.mark.parametrize("before", [None, "SUBNET"])
def test_a_graph_leaves_the_process_environment_as_it_found_it(monkeypatch, before) -> None:
    """Its own context gets loopback discovery; the variable is back as it was once the graph is up."""
    if before is None:
        monkeypatch.delenv("ROS_AUTOMATIC_DISCOVERY_RANGE", raising=False)
    else:
        monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", before)
    with RosGraph([]) as g:
        assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == before
        assert g.probe.get_name() == "probe"
    assert os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == before
