"""Eq. 41-44: the surface, the law's closed loop on a double integrator, and the chattering bound."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.core.sliding_mode import (
    ErrorRateFilter,
    SlidingModeGains,
    SurfaceIntegral,
    minimum_boundary_layer,
    sig,
    sliding_mode_acceleration,
    sliding_surface,
)

PAPER = SlidingModeGains()


def test_paper_gains_are_the_defaults() -> None:
    g = PAPER
    assert (g.alpha, g.beta, g.gamma, g.rho, g.k0, g.kp, g.kd) == (20, 20, 1.8, 7 / 9, 35, 39, 0.1)


def test_surface_is_eq43_outside_epsilon() -> None:
    e, e_dot = np.array([0.2, -0.05]), np.array([0.1, 0.3])
    expected = e_dot + 20 * np.abs(e) ** 1.8 * np.sign(e) + 20 * np.abs(e) ** (7 / 9) * np.sign(e)
    np.testing.assert_allclose(sliding_surface(e, e_dot, PAPER), expected)


def test_no_singularity_at_zero_error() -> None:
    a, s = sliding_mode_acceleration(np.zeros(3), np.array([0.0, 1.0, -1.0]), PAPER)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(s))
    # The unregularised Eq. 44 term beta rho |e|^(rho-1) e_dot is infinite at e = 0 with e_dot != 0.
    with np.errstate(divide="ignore"):
        assert np.isinf(PAPER.beta * PAPER.rho * np.abs(0.0) ** (PAPER.rho - 1.0))


def simulate(e0: float, gains: SlidingModeGains, dt: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """Ideal double integrator e_dd = a (the law with an exact model), zero-order hold at dt."""
    e, v = np.array([e0]), np.array([0.0])
    es, ss = [], []
    for _ in range(int(t_end / dt)):
        a, s = sliding_mode_acceleration(e, v, gains)
        for _ in range(10):                       # integrate the hold finely
            v = v + a * dt / 10
            e = e + v * dt / 10
        es.append(e[0])
        ss.append(s[0])
    return np.array(es), np.array(ss)


def test_closed_loop_converges_fast_and_stays(dt=0.004) -> None:
    gains = SlidingModeGains(boundary_layer=minimum_boundary_layer(PAPER, dt) * 2)
    errors, surfaces = simulate(0.5, gains, dt, 2.0)
    assert abs(errors[-1]) < 1e-4
    assert np.all(np.abs(errors[int(1.0 / dt):]) < 2e-3)     # converged within a second from 0.5 rad
    assert abs(surfaces[-1]) < 1e-3


def test_boundary_layer_below_the_sampling_bound_chatters(dt=0.004) -> None:
    phi_min = minimum_boundary_layer(PAPER, dt)
    assert phi_min == pytest.approx(35 * dt / (1 - 39 * dt))
    # Linear layer: s_{k+1} = (1 - (K0/Phi + kp) dt) s_k. Below the bound the factor passes -1.
    for phi, stable in ((phi_min * 2, True), (phi_min / 3, False)):
        factor = 1 - (PAPER.k0 / phi + PAPER.kp) * dt
        assert (abs(factor) < 1) == stable
    _, s_thin = simulate(0.5, SlidingModeGains(boundary_layer=phi_min / 3), dt, 1.5)
    _, s_thick = simulate(0.5, SlidingModeGains(boundary_layer=phi_min * 2), dt, 1.5)
    tail = int(0.5 / dt)
    assert np.count_nonzero(np.diff(np.sign(s_thin[-tail:]))) > 10 * max(
        1, np.count_nonzero(np.diff(np.sign(s_thick[-tail:]))))


def test_sig_and_bad_gains() -> None:
    np.testing.assert_allclose(sig(np.array([-4.0, 4.0]), 0.5), [-2.0, 2.0])
    with pytest.raises(ValueError):
        SlidingModeGains(gamma=0.5)


def test_acceleration_is_eq44_written_out(rng) -> None:
    # The law from its definition, term by term, across |e| = 0, inside and outside epsilon, both signs.
    g = SlidingModeGains(epsilon=1e-3)
    e = np.concatenate([[0.0, 1e-3, -1e-3], rng.choice([-1, 1], 30) * 10 ** rng.uniform(-6, 0, 30)])
    e_dot = rng.normal(size=e.size)
    inside = np.abs(e) < g.epsilon
    phi = np.where(inside, g.epsilon ** (g.rho - 1) * e, np.sign(e) * np.abs(e) ** g.rho)
    with np.errstate(divide="ignore"):
        phi_slope = np.where(inside, g.epsilon ** (g.rho - 1), g.rho * np.abs(e) ** (g.rho - 1))
    s = e_dot + g.alpha * np.sign(e) * np.abs(e) ** g.gamma + g.beta * phi
    expected = (-(g.alpha * g.gamma * np.abs(e) ** (g.gamma - 1) + g.beta * phi_slope) * e_dot
                - g.k0 * np.clip(s / g.boundary_layer, -1, 1) - g.kp * s - g.kd * e_dot)
    a, s_out = sliding_mode_acceleration(e, e_dot, g)
    np.testing.assert_allclose(s_out, s, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s_out, sliding_surface(e, e_dot, g), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a, expected, rtol=1e-12, atol=1e-10)


def hold_against(disturbance: float, gains: SlidingModeGains, dt: float = 0.004, t_end: float = 4.0
                 ) -> tuple[float, float, SurfaceIntegral]:
    """A double integrator pushed by a constant ``disturbance`` (rad/s^2, a payload the model lacks), held at
    e = 0 by the law with its surface integral (on when ``gains.integral_gain`` > 0): (final e, final s, the
    integral), integrated finely between the law's zero-order-hold samples."""
    e, v, integral = np.array([0.0]), np.array([0.0]), SurfaceIntegral(np.array([100.0]))   # N m, unit inertia
    for _ in range(round(t_end / dt)):
        a, s = sliding_mode_acceleration(e, v, gains)
        if gains.integral_gain > 0:
            a = a - integral.acceleration(s, gains, dt, np.ones(1))
        for _ in range(10):
            v = v + (a + disturbance) * dt / 10
            e = e + v * dt / 10
    return float(e[0]), float(sliding_surface(e, v, gains)[0]), integral


def test_without_the_integral_a_constant_disturbance_leaves_the_layers_standing_surface() -> None:
    # Inside the layer at rest: 0 = -(K0/Phi + kp) s + d, so s = d / (K0/Phi + kp) and e solves s(e) = that.
    gains, d = SlidingModeGains(boundary_layer=1.0), 5.0
    e, s, _ = hold_against(d, gains)
    assert s == pytest.approx(d / (gains.k0 / gains.boundary_layer + gains.kp), rel=1e-3)
    assert abs(e) > 1e-4


def test_the_surface_integral_removes_the_standing_error_and_holds_the_disturbance() -> None:
    gains, d = SlidingModeGains(boundary_layer=1.0, integral_gain=300.0), 5.0
    e, s, integral = hold_against(d, gains)
    assert abs(e) < 1e-6 and abs(s) < 1e-5
    assert gains.integral_gain * integral.sigma[0] == pytest.approx(d, rel=1e-4)   # it carries the disturbance


def test_the_surface_integral_is_frozen_outside_the_layer_and_holds_at_most_its_share_of_the_effort() -> None:
    gains = SlidingModeGains(boundary_layer=1.0, integral_gain=300.0, integral_limit=0.25)
    integral, inertia = SurfaceIntegral(np.array([8.0, 8.0, 150.0])), np.array([2.0, 0.5, 3.0])   # N m, kg m^2
    held = integral.acceleration(np.array([0.5, 3.0, 0.5]), gains, 0.004, inertia)   # |s| = 3 > Phi: reaching
    np.testing.assert_allclose(held, [300.0 * 0.5 * 0.004, 0.0, 300.0 * 0.5 * 0.004])
    for _ in range(2000):
        held = integral.acceleration(np.array([0.5, -0.5, 0.5]), gains, 0.004, inertia)
    np.testing.assert_allclose(inertia * held, [2.0, -2.0, 37.5])          # a quarter of each effort limit


def test_a_retune_keeps_what_the_integral_holds_and_refuses_to_drop_it() -> None:
    old, integral = SlidingModeGains(integral_gain=300.0), SurfaceIntegral(np.array([100.0]))
    for _ in range(100):
        integral.acceleration(np.array([0.2]), old, 0.004, np.ones(1))
    held = old.integral_gain * integral.sigma[0]
    integral.retune(old, SlidingModeGains(integral_gain=50.0))
    assert 50.0 * integral.sigma[0] == pytest.approx(held)
    for refused, reason in ((SlidingModeGains(integral_gain=0.0), "would drop"),
                            (SlidingModeGains(integral_gain=50.0, integral_limit=0.1), "lower integral_limit")):
        with pytest.raises(ValueError, match=reason):
            integral.retune(SlidingModeGains(integral_gain=50.0), refused)
        assert 50.0 * integral.sigma[0] == pytest.approx(held)              # a refused retune changes nothing
    integral.reset()
    integral.retune(SlidingModeGains(integral_gain=50.0), SlidingModeGains(integral_gain=0.0))


def test_the_rate_filter_is_a_first_order_lag_from_its_first_sample() -> None:
    """Against the continuous first-order step response u (1 - exp(-t / tau)), which the exact discretisation
    meets at every sample, and the stationary variance of white noise through it, a / (2 - a) with
    a = 1 - exp(-dt / tau) (the AR(1) process y_k = (1 - a) y_(k-1) + a x_k)."""
    tau, dt = 0.01, 0.004
    f = ErrorRateFilter()
    assert f(np.zeros(2), tau, dt).tolist() == [0.0, 0.0]        # the first sample passes: nothing to lag behind
    out = [f(np.array([1.0, -2.0]), tau, dt).copy() for _ in range(10)]
    t = dt * np.arange(1, 11)
    np.testing.assert_allclose(np.array(out), np.outer(1 - np.exp(-t / tau), [1.0, -2.0]), rtol=1e-12)
    noise = np.random.default_rng(3).normal(0.0, 1.0, (20000, 1))
    f.restart()
    filtered = np.array([f(x, tau, dt)[0] for x in noise])
    a = 1 - np.exp(-dt / tau)
    assert np.var(filtered[100:]) == pytest.approx(a / (2 - a), rel=0.05)


def test_the_rate_filter_off_follows_its_input_so_turning_it_on_is_bumpless() -> None:
    f = ErrorRateFilter()
    for x in (0.3, 0.5, 0.7):
        assert f(np.array([x]), 0.0, 0.004)[0] == x
    assert f(np.array([0.7]), 0.02, 0.004)[0] == pytest.approx(0.7)     # switched on at a steady rate: no step
    f.restart()
    assert f(np.array([-4.0]), 0.02, 0.004)[0] == -4.0                    # restarted: the measurement again


def test_a_negative_filter_time_constant_is_refused() -> None:
    with pytest.raises(ValueError, match="filter"):
        SlidingModeGains(error_rate_filter=-0.01)
