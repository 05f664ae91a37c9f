"""Eq. 27-28 and the psi switch: hysteresis and rate limit."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.core.criteria import (
    CriteriaReading,
    PrioritySwitch,
    SwitchingParameters,
    manipulability_ratio,
    target_distance,
)


def test_eq27_distance() -> None:
    assert target_distance([1, 2, 2], [0, 0, 0]) == pytest.approx(3.0)


def test_eq28_is_squared_condition_number(rng) -> None:
    j = rng.normal(size=(3, 6))
    assert manipulability_ratio(j) == pytest.approx(np.linalg.cond(j) ** 2, rel=1e-9)
    assert manipulability_ratio(np.hstack([np.eye(3), np.zeros((3, 3))])) == pytest.approx(1.0)
    assert manipulability_ratio(np.array([[1.0, 0, 0], [2.0, 0, 0], [0, 0, 1.0]])) == float("inf")


def reading(distance: float, mu: float = 5.0, t: float = 0.0) -> CriteriaReading:
    return CriteriaReading(tcp_distance=distance, platform_distance=distance, mu=mu, tcp_time=t)


def test_psi_rate_limited_and_hysteretic() -> None:
    p = SwitchingParameters(reach=0.7, reach_hysteresis=0.1, psi_rate=1.0)
    switch = PrioritySwitch(p, psi=0.0)
    dt = 0.01
    psis = [switch.update(reading(0.5), dt) for _ in range(150)]
    assert max(np.diff([0.0] + psis)) <= 1.0 * dt + 1e-12          # never jumps
    assert psis[-1] == 1.0
    for d in (0.75, 0.65, 0.79, 0.61):                               # inside the band: stays TCP-first
        assert switch.update(reading(d), dt) == 1.0
    switch.update(reading(0.85), dt)                                 # leaves the band: platform first
    assert switch.psi < 1.0 and "reach" in switch.reason


def test_singularity_and_time_criteria_hand_over_to_platform() -> None:
    p = SwitchingParameters(mu_max=400.0, mu_hysteresis=100.0, max_tcp_time=5.0, psi_rate=100.0)
    switch = PrioritySwitch(p, psi=1.0)
    switch.update(reading(0.3), 0.01)
    assert switch.update(reading(0.3, mu=600.0), 0.01) == 0.0 and "singular" in switch.reason
    assert switch.update(reading(0.3, mu=450.0), 0.01) == 0.0        # still inside the hysteresis band
    assert switch.update(reading(0.3, mu=200.0), 0.01) == 1.0
    assert switch.update(reading(0.3, t=6.0), 0.01) == 0.0 and "too long" in switch.reason


@pytest.mark.parametrize("spread", [1.0, 1e-2, 1e-4, 1e-6])
def test_eq28_closed_form_meets_lapack_near_singularities_and_double_eigenvalues(rng, spread) -> None:
    # The 3 x 3 closed form must agree with LAPACK where mu is large and where two eigenvalues (nearly) coincide.
    for _ in range(200):
        u, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        v, _ = np.linalg.qr(rng.normal(size=(6, 3)))
        sigma = np.sort(rng.uniform(spread, 1.0, 3))[::-1]
        if rng.uniform() < 0.3:
            sigma[2] = sigma[1] * (1 + 1e-9 * rng.normal())     # a double eigenvalue
        j = u @ np.diag(sigma) @ v.T
        expected = (sigma[0] / sigma[2]) ** 2
        assert manipulability_ratio(j) == pytest.approx(expected, rel=1e-7)


@pytest.mark.parametrize(("distance", "first"), [(0.605, 1.0), (0.69, 1.0), (0.71, 0.0), (0.79, 0.0)])
def test_after_a_reset_the_reach_criterion_starts_from_the_side_the_reading_is_on(distance, first) -> None:
    """Issue 21 item 3a: a target inside the hysteresis band [0.6, 0.8] right after a new goal is judged by which
    side of the threshold (0.7) it lies on; before, the switch assumed "out of reach" and a target at the home
    posture's 0.605 m stayed platform-first for good. The psi trace then ramps toward ``first``."""
    switch = PrioritySwitch(SwitchingParameters(reach=0.7, reach_hysteresis=0.1, psi_rate=1.0), psi=0.5)
    switch.reset()
    psis = [switch.update(reading(distance), 0.01) for _ in range(60)]
    ramp = np.clip(0.5 + (1.0 if first else -1.0) * 0.01 * np.arange(1, 61), 0.0, 1.0)
    np.testing.assert_allclose(psis, ramp, atol=1e-12, err_msg="psi ramps at psi_rate toward the reading's side")


@pytest.mark.parametrize(("mu", "first"), [(350.0, 1.0), (450.0, 0.0)])
def test_after_a_reset_the_singularity_criterion_starts_from_the_side_the_reading_is_on(mu, first) -> None:
    """The same for mu inside its band [300, 500]: 350 is below mu_max (TCP first), 450 above it."""
    switch = PrioritySwitch(SwitchingParameters(mu_max=400.0, mu_hysteresis=100.0, psi_rate=100.0), psi=0.5)
    switch.reset()
    assert switch.update(reading(0.3, mu=mu), 0.01) == first
