"""Double-power nonsingular terminal sliding mode (paper Eq. 41-44), per actuator.

With the position error e = q - q_d and its rate e_dot (Eq. 42 read with x_1 =
e, x_2 = e_dot), the surface of Eq. 43 is

    s = e_dot + alpha sig(e)^gamma + beta phi(e),   sig(x)^a = |x|^a sign(x),

with gamma > 1 and 0 < rho < 1. The paper prints "sin(x_1)^rho" for the last
term; sig is meant (a sine would not give the finite-time Lemma 2 dynamics).
phi(e) = sig(e)^rho outside |e| < eps and its secant line eps^(rho-1) e inside,
so phi' = rho |e|^(rho-1) of Eq. 44 stays bounded and the law has no
singularity at e = 0.

The commanded acceleration (to be multiplied by the inertia) is the
equivalent control of Eq. 44 plus the reaching law
s_dot = -K0 sat(s / Phi) - k_p s, and a small damping -k_D e_dot:

    a = -(alpha gamma |e|^(gamma-1) + beta phi'(e)) e_dot - K0 sat(s/Phi) - k_p s - k_D e_dot.

Chattering: sign(s) of the proof (Eq. 48) is replaced by sat(s/Phi), a boundary
layer. In discrete time at period dt the layer's loop gain K0/Phi + k_p must
satisfy (K0/Phi + k_p) dt < 1 or the sampled loop chatters by itself;
``minimum_boundary_layer`` gives the smallest Phi that does.

Extension beyond the paper (``integral_gain`` > 0; off in the §5 experiments, on in the robot's
config/hybrid_controller.yaml): inside the boundary layer the law is linear in s, so a constant disturbance d
the model lacks (a payload) is held only with s = d / (K0/Phi + k_p) != 0, i.e. a standing error e. An
integral of s adds -k_I sigma, sigma = int s dt, integrated only while |s| < Phi (frozen while reaching:
the idea of Seshagiri & Khalil's conditional integrator, Automatica 41(1), 2005, in a simpler
freeze-and-clamp form), and clamped so that the torque it holds on each actuator, M_jj k_I sigma_j, stays
within ``integral_limit`` times that actuator's effort limit: pushing into an obstacle it can add no more.
At rest it settles at k_I sigma = d with s = 0, hence e = 0; inside the layer s obeys
s_dd + (K0/Phi + k_p) s_d + k_I s = 0, critically damped at k_I = (K0/Phi + k_p)^2 / 4.

Extension beyond the paper (``error_rate_filter`` > 0; off in the paper's law): near e = 0 the law's gain on
e_dot is large (beta epsilon^(rho-1) + K0/Phi + k_p, 200 1/s with the §5 gains), so the noise of a measured
velocity (the hub speeds') comes out as torque noise, and through the platform it shakes the arm too. The law can
use a first-order low-pass of e_dot instead, time constant tau (s), discretised exactly:
e_dot_f += (1 - exp(-dt/tau)) (e_dot - e_dot_f). White noise of period dt loses a factor of about
sqrt(dt / (2 tau)) of its amplitude; the price is a lag of tau in the surface's rate. Eq. 42 leaves the
measurement of x_2 open; the filtered rate is one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class SlidingModeGains:
    """The paper's §5 gains as defaults."""

    alpha: float = 20.0
    beta: float = 20.0
    gamma: float = 1.8
    rho: float = 7.0 / 9.0
    k0: float = 35.0
    kp: float = 39.0
    kd: float = 0.1
    boundary_layer: float = 0.5    # Phi, in the units of s (rad/s)
    epsilon: float = 1e-3          # rad, where phi turns linear
    integral_gain: float = 0.0     # k_I (1/s^2) of the conditional integral of s; 0: the paper's law
    integral_limit: float = 0.2    # share of each actuator's effort limit the integral may hold
    error_rate_filter: float = 0.0  # s, time constant of the low-pass on e_dot; 0: the paper's law (none)

    def __post_init__(self) -> None:
        if not (self.alpha > 0 and self.beta > 0 and self.gamma > 1 and 0 < self.rho < 1):
            raise ValueError(f"Eq. 43 needs alpha, beta > 0, gamma > 1, 0 < rho < 1, got {self}")
        if not (self.k0 >= 0 and self.kp >= 0 and self.kd >= 0 and self.boundary_layer > 0 and self.epsilon > 0):
            raise ValueError(f"K0, k_p, k_D must be >= 0 and Phi, epsilon > 0, got {self}")
        if not (self.integral_gain >= 0 and 0 <= self.integral_limit <= 1):
            raise ValueError(f"k_I must be >= 0 and its limit a share in [0, 1], got {self}")
        if not self.error_rate_filter >= 0:
            raise ValueError(f"the error rate's filter time constant must be >= 0 s, got {self}")


def minimum_boundary_layer(gains: SlidingModeGains, dt: float) -> float:
    """Smallest Phi with (K0/Phi + k_p) dt < 1, i.e. a sampled reaching law that does not chatter."""
    margin = 1.0 - gains.kp * dt
    if margin <= 0:
        raise ValueError(f"k_p dt = {gains.kp * dt:.2f} >= 1: the control period {dt} s is too long for k_p")
    return gains.k0 * dt / margin


def sig(x: NDArray[np.float64], power: float) -> NDArray[np.float64]:
    """sig(x)^a = |x|^a sign(x)."""
    return np.abs(x) ** power * np.sign(x)


def _phi(e: NDArray[np.float64], g: SlidingModeGains) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """phi(e) and phi'(e): sig(e)^rho regularised inside |e| < epsilon."""
    inside = np.abs(e) < g.epsilon
    slope_inside = g.epsilon ** (g.rho - 1.0)
    safe = np.where(inside, g.epsilon, np.abs(e))
    value = np.where(inside, slope_inside * e, sig(e, g.rho))
    derivative = np.where(inside, slope_inside, g.rho * safe ** (g.rho - 1.0))
    return value, derivative


def sliding_surface(e: NDArray[np.float64], e_dot: NDArray[np.float64], g: SlidingModeGains) -> NDArray[np.float64]:
    """Eq. 43."""
    return e_dot + g.alpha * sig(e, g.gamma) + g.beta * _phi(e, g)[0]


def sliding_mode_acceleration(e: NDArray[np.float64], e_dot: NDArray[np.float64],
                              g: SlidingModeGains) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(commanded acceleration, s): Eq. 44's equivalent term plus the saturated reaching law.

    Per actuator of the 1-D e, e_dot, in floats (for the robot's 10 faster than numpy's small calls), one power per
    exponent:
    sig(e)^gamma = e |e|^(gamma-1); with m = max(|e|, epsilon), phi(e) = e m^(rho-1) and phi'(e) = m^(rho-1)
    inside |e| < epsilon, rho m^(rho-1) outside; K0 sat(s / Phi) = (K0 / Phi) clip(s, -Phi, Phi).
    """
    alpha, beta, gamma, rho, epsilon, layer = g.alpha, g.beta, g.gamma, g.rho, g.epsilon, g.boundary_layer
    inside_power = beta * epsilon ** (rho - 1.0)
    k0, kp, kd = g.k0 / layer, g.kp, g.kd
    acceleration, surface = [], []
    for x, x_dot in zip(e.tolist(), e_dot.tolist(), strict=True):
        magnitude = abs(x)
        alpha_power = alpha * magnitude ** (gamma - 1.0)
        if magnitude < epsilon:
            beta_power = inside_power
            slope = gamma * alpha_power + beta_power + kd        # Eq. 44's factor of e_dot, with the damping k_D
        else:
            beta_power = beta * magnitude ** (rho - 1.0)
            slope = gamma * alpha_power + beta_power * rho + kd
        s = x_dot + x * (alpha_power + beta_power)
        acceleration.append(-k0 * min(max(s, -layer), layer) - kp * s - slope * x_dot)
        surface.append(s)
    return np.array(acceleration), np.array(surface)


class SurfaceIntegral:
    """The integral sigma of s (the module's extension), per actuator, with its bumpless retune.

    ``effort_limits`` (N m, per actuator) bound what it may hold; none given: it holds nothing."""

    def __init__(self, effort_limits: NDArray[np.float64]) -> None:
        self.effort_limits = np.asarray(effort_limits, dtype=float)
        self.sigma = np.zeros(self.effort_limits.shape)

    def acceleration(self, s: NDArray[np.float64], g: SlidingModeGains, dt: float,
                     inertia_diagonal: NDArray[np.float64]) -> NDArray[np.float64]:
        """Integrate s over ``dt`` where |s| < Phi, clamp to the torque limit through ``inertia_diagonal`` (the
        law's M_jj), and return k_I sigma (to subtract from the law's acceleration)."""
        sigma = self.sigma + np.where(np.abs(s) < g.boundary_layer, s * dt, 0.0)
        bound = g.integral_limit * self.effort_limits / (g.integral_gain * inertia_diagonal)
        self.sigma = np.minimum(np.maximum(sigma, -bound), bound)
        return g.integral_gain * self.sigma

    def reset(self) -> None:
        self.sigma = np.zeros_like(self.sigma)

    def retune(self, old: SlidingModeGains, new: SlidingModeGains) -> None:
        """Rescale sigma so that k_I sigma (the acceleration it holds) is the same under ``new``. ``ValueError``
        for a change that would drop some of it in one period (k_I = 0 or a lower limit while it holds any)."""
        held = old.integral_gain * self.sigma
        holding = np.abs(held).max(initial=0.0) > 1e-9
        if holding and new.integral_gain <= 0:
            raise ValueError(f"integral_gain 0 would drop the {np.abs(held).max():.3g} rad/s^2 the surface "
                             "integral holds at once")
        if holding and new.integral_limit < old.integral_limit:
            raise ValueError("a lower integral_limit could drop some of what the surface integral holds at once; "
                             "lower it while the node is inactive")
        self.sigma = held / new.integral_gain if new.integral_gain > 0 else np.zeros_like(self.sigma)


class ErrorRateFilter:
    """The low-pass on e_dot (the module's second extension), per actuator. Its first sample after ``restart``
    passes unfiltered, so the law never starts from a rate it did not measure."""

    def __init__(self) -> None:
        self.rate: NDArray[np.float64] | None = None

    def __call__(self, e_dot: NDArray[np.float64], time_constant: float, dt: float) -> NDArray[np.float64]:
        """The filtered e_dot after one more period ``dt``; with ``time_constant`` 0, ``e_dot`` itself (and the
        filter follows it, so that turning the filter on later is bumpless)."""
        if self.rate is None or time_constant <= 0:
            self.rate = np.asarray(e_dot, dtype=float)     # never changed in place: no copy needed
        else:
            self.rate = self.rate + (1.0 - np.exp(-dt / time_constant)) * (e_dot - self.rate)
        return self.rate

    def restart(self) -> None:
        self.rate = None
