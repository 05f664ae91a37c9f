"""The controller's safety envelope: the constant-deceleration stop and the reference limiter, from first principles."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.core.reference_limiter import ReferenceLimiter
from mobmanip_ros.core.stopping import StoppingTrajectory

DT = 0.004


def test_stop_starts_at_the_state_and_rests_after_v0_squared_over_2a() -> None:
    v0, a = np.array([2.0, -1.0, 0.0]), np.array([4.0, 2.0, 1.0])
    stop = StoppingTrajectory(np.array([1.0, 0.5, -0.3]), v0, a)
    s0 = stop.sample(0.0)
    assert np.array_equal(s0.position, [1.0, 0.5, -0.3]) and np.array_equal(s0.velocity, v0)
    assert stop.duration == pytest.approx(0.5)
    end = stop.sample(10.0)
    assert np.allclose(end.velocity, 0.0) and np.allclose(end.acceleration, 0.0)
    assert np.allclose(end.position - s0.position, np.sign(v0) * v0**2 / (2 * a))


def test_stop_velocity_is_the_derivative_of_its_position() -> None:
    stop = StoppingTrajectory(np.zeros(2), np.array([1.5, -0.7]), np.array([3.0, 1.0]))
    for t in np.linspace(0.01, 0.9, 25):
        h = 1e-6
        numeric = (stop.sample(t + h).position - stop.sample(t - h).position) / (2 * h)
        assert np.allclose(numeric, stop.sample(t).velocity, atol=1e-5)
        assert np.all(np.abs(stop.sample(t).velocity) <= np.abs([1.5, 0.7]) + 1e-12)


def test_stop_refuses_a_zero_deceleration() -> None:
    with pytest.raises(ValueError):
        StoppingTrajectory(np.zeros(1), np.ones(1), np.zeros(1))


def smooth_reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = 2.0
    return (np.array([0.3 * np.sin(w * t), 0.1 * t]), np.array([0.3 * w * np.cos(w * t), 0.1]),
            np.array([-0.3 * w * w * np.sin(w * t), 0.0]))


def test_a_reference_within_the_envelope_passes_unchanged() -> None:
    limiter = ReferenceLimiter(np.array([3.0, 3.0]), np.array([4.0, 4.0]), DT)
    p, v, _ = smooth_reference(0.0)
    limiter.reset(p, v)
    rng = np.random.default_rng(3)
    t = 0.0
    for _ in range(500):
        t += DT * rng.uniform(0.5, 1.5)     # delivery jitter
        p, v, a = smooth_reference(t)
        out = limiter.step(p, v, a, DT)
        assert not out.limited and out.excess == 0.0
        assert np.array_equal(out.position, p) and np.array_equal(out.velocity, v)


def test_a_step_is_followed_within_the_velocity_and_acceleration_limits_without_overshoot() -> None:
    v_max, a_max = np.array([3.0]), np.array([4.0])
    limiter = ReferenceLimiter(v_max, a_max, DT)
    limiter.reset(np.zeros(1), np.zeros(1))
    target = np.array([1.0])
    positions, velocities, excess = [], [], []
    for _ in range(1000):
        out = limiter.step(target, np.zeros(1), np.zeros(1), DT)
        positions.append(out.position[0])
        velocities.append(out.velocity[0])
        excess.append(out.excess)
        if not out.limited:
            break
    positions, velocities = np.array(positions), np.array(velocities)
    accelerations = np.diff(np.concatenate([[0.0], velocities])) / DT
    assert np.all(np.abs(velocities) <= v_max[0] + 1e-12)
    assert np.all(np.abs(accelerations) <= a_max[0] + 1e-9)
    assert positions.max() <= 1.0 + 1e-3                      # no overshoot
    assert excess[0] == pytest.approx(1.0, abs=1e-3)         # the held-back part is reported
    # Time-optimal bang-bang over 1 rad at 4 rad/s^2 takes 2 sqrt(1/4) = 1 s; the final exponential approach adds
    # a few time constants.
    assert 1.0 <= len(positions) * DT <= 2.0
    assert not out.limited and out.position[0] == 1.0          # rejoined pass-through at the target


def test_arming_far_from_the_reference_starts_at_the_measured_state() -> None:
    limiter = ReferenceLimiter(np.full(3, 3.0), np.full(3, 4.0), DT)
    measured = np.array([0.2, -0.4, 1.0])
    limiter.reset(measured, np.zeros(3))
    out = limiter.step(measured + 0.2, np.zeros(3), np.zeros(3), DT)
    assert out.limited
    assert np.all(np.abs(out.position - measured) <= 4.0 * DT * DT + 1e-12)  # one acceleration-limited step


def test_a_planner_stepping_its_own_clock_passes_under_delivery_jitter() -> None:
    """The planner integrates a fixed step on its own timer; the controller reads the newest at its own
    jittered times (±1 ms and ±1.5 ms here), so it sees 0, 1 or 2 new steps per period."""
    limiter = ReferenceLimiter(np.full(2, 3.0), np.full(2, 4.0), DT)
    velocity = np.array([1.2, -0.8])
    limiter.reset(np.zeros(2), velocity)
    rng = np.random.default_rng(5)
    planner_times = np.arange(1, 2000) * DT + rng.uniform(-1.5e-3, 1.5e-3, 1999)
    last_read = 0.0
    for k in range(1, 1500):
        read = k * DT + rng.uniform(-1e-3, 1e-3)
        steps = int(np.count_nonzero(planner_times <= read))
        out = limiter.step(steps * velocity * DT, velocity, np.zeros(2), read - last_read)
        last_read = read
        assert not out.limited, k


def test_a_static_reference_with_a_velocity_does_not_carry_the_arm_away() -> None:
    """A rogue reference: the measured pose, with +3.14 rad/s in its velocity field (before: 1.2 rad away)."""
    limiter = ReferenceLimiter(np.array([3.14]), np.array([4.0]), DT)
    limiter.reset(np.zeros(1), np.zeros(1))
    positions = [limiter.step(np.zeros(1), np.array([3.14]), np.zeros(1), DT).position[0] for _ in range(500)]
    assert max(positions) < 0.01 and abs(positions[-1]) < 1e-3


def test_a_reference_that_stops_but_keeps_its_velocity_is_followed_to_where_it_stopped() -> None:
    """Positions ramp up at 2 rad/s^2 to 0.5 rad/s (passed through), stop at 1 rad; the velocity stays 0.5."""
    limiter = ReferenceLimiter(np.array([3.14]), np.array([4.0]), DT)
    limiter.reset(np.zeros(1), np.zeros(1))
    positions, p, v = [], 0.0, 0.0
    for _ in range(1500):
        v = min(v + 2.0 * DT, 0.5)
        p = min(p + v * DT, 1.0)
        positions.append(limiter.step(np.array([p]), np.array([v]), np.zeros(1), DT).position[0])
    # Detecting the disagreement takes (tolerance / v); then it brakes from v: v^2 / (2 a).
    bound = (0.05 + 2 * 3.14 * DT) + 0.5**2 / (2 * 4.0)
    assert max(positions) <= 1.0 + bound, max(positions)
    assert abs(positions[-1] - 1.0) < 0.01


def test_after_a_step_a_moving_reference_is_caught_and_passed_through_again() -> None:
    limiter = ReferenceLimiter(np.array([3.0]), np.array([4.0]), DT)
    limiter.reset(np.zeros(1), np.zeros(1))
    start, limited = 0.3, []
    for k in range(600):
        position = start + 0.5 * k * DT                  # 0.3 rad ahead at once, then 0.5 rad/s
        limited.append(limiter.step(np.array([position]), np.array([0.5]), np.zeros(1), DT).limited)
    assert limited[0] and not any(limited[-100:]), "rejoined pass-through once caught up"


def test_an_absurd_reference_is_survived_and_the_limiter_recovers_from_it() -> None:
    """A hostile publisher's finite but absurd reference (1e308) for a few periods, then the arm's pose again:
    no overflow (before: the velocity check's sum overflowed to inf and kept the limiter out of pass-through
    until it was reset), the limited reference stays within its velocity limit, and it passes through again."""
    limiter = ReferenceLimiter(np.array([3.0]), np.array([4.0]), DT)
    limiter.reset(np.zeros(1), np.zeros(1))
    outputs = []
    with np.errstate(over="raise", invalid="raise"):
        for _ in range(5):
            outputs.append(limiter.step(np.array([1e308]), np.array([1e308]), np.array([1e308]), DT))
        for _ in range(2500):       # 10 s of the arm's pose with no velocity
            outputs.append(limiter.step(np.zeros(1), np.zeros(1), np.zeros(1), DT))
    assert all(abs(out.velocity[0]) <= 3.0 for out in outputs)
    assert not outputs[-1].limited and outputs[-1].position[0] == 0.0
