"""Domain reservation: two sessions on one machine never share a ROS domain; a killed one leaks nothing."""
from __future__ import annotations

import subprocess
import sys

from mobmanip_ros.ros.domains import DomainReservation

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
