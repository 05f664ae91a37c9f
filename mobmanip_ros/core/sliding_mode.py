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

    def __post_init__(self) -> None:
        if not (self.alpha > 0 and self.beta > 0 and self.gamma > 1 and 0 < self.rho < 1):
            raise ValueError(f"Eq. 43 needs alpha, beta > 0, gamma > 1, 0 < rho < 1, got {self}")
        if not (self.k0 >= 0 and self.kp >= 0 and self.kd >= 0 and self.boundary_layer > 0 and self.epsilon > 0):
            raise ValueError(f"K0, k_p, k_D must be >= 0 and Phi, epsilon > 0, got {self}")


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
