"""Torque controllers of the 10 actuators behind one interface: Hybrid (§4.2), plain SMC and PID.

* ``hybrid``: tau = tau_ff + M(q) a_smc. The feed-forward is the model of Eq. 11
  along the reference, arm H(q) q_dd_d + C(q, q_dot) q_dot_d + G(q) (+ friction
  when the model has it) and wheels Eq. 10, from the nominal model or an
  identified one; a_smc is the sliding-mode acceleration of ``sliding_mode``;
  M is the nominal block-diagonal inertia of Eq. 11 (always positive definite).
* ``smc``: the same sliding-mode law with no model: tau = M0 a_smc with M0 the
  constant diagonal of the inertia at the start pose (no feed-forward, no gravity).
* ``pid``: tau = K_p e + K_i int(e) + K_d e_dot, independent per actuator
  (anti-windup: the integral is clamped to ``integral_limit`` N m / K_i).
All return the torque split into feed-forward and feedback parts for logging
(Fig. 12-13 of the paper), before saturation; ``saturate`` clips to the limits.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics
from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.sliding_mode import SlidingModeGains, sliding_mode_acceleration

N = 10
MODES = ("hybrid", "smc", "pid")


@dataclass(frozen=True)
class ActuatorState:
    """Measured positions (rad) and velocities (rad/s) of wheels A-D then arm joints."""

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]


@dataclass(frozen=True)
class ActuatorReference:
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]


@dataclass(frozen=True)
class ControlOutput:
    feedforward: NDArray[np.float64]
    feedback: NDArray[np.float64]

    @property
    def torque(self) -> NDArray[np.float64]:
        return self.feedforward + self.feedback


class Controller(Protocol):
    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput: ...

    def reset(self) -> None: ...


def _errors(state: ActuatorState, reference: ActuatorReference) -> tuple[np.ndarray, np.ndarray]:
    q = finite_vector("measured position", state.position, N)
    v = finite_vector("measured velocity", state.velocity, N)
    return q - finite_vector("reference position", reference.position, N), \
        v - finite_vector("reference velocity", reference.velocity, N)


@dataclass
class HybridController:
    """Dynamic feed-forward plus sliding mode (paper Fig. 5)."""

    dynamics: CombinedDynamics
    gains: SlidingModeGains = field(default_factory=SlidingModeGains)
    identified_arm: ArmDynamics | None = None

    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput:
        e, e_dot = _errors(state, reference)
        q_arm, v_arm = state.position[4:], state.velocity[4:]
        v_d, a_d = reference.velocity, finite_vector("reference acceleration", reference.acceleration, N)
        arm = self.feedforward_arm
        h = arm.mass_matrix(q_arm)
        feedforward = np.concatenate([
            self.dynamics.platform.inverse_dynamics(v_d[:4], a_d[:4]),
            h @ a_d[4:] + arm.coriolis_matrix(q_arm, v_arm) @ v_d[4:] + arm.gravity(q_arm) + arm.friction(v_d[4:]),
        ])
        a_smc, _ = sliding_mode_acceleration(e, e_dot, self.gains)
        # The law's inertia is the nominal one; with the nominal feed-forward its H is reused.
        inertia = self.dynamics.mass_matrix(q_arm) if arm is not self.dynamics.arm else self._block(h)
        return ControlOutput(feedforward, inertia @ a_smc)

    def _block(self, arm_inertia: NDArray[np.float64]) -> NDArray[np.float64]:
        out = np.zeros((N, N))
        out[:4, :4] = self.dynamics.platform.mass_matrix()
        out[4:, 4:] = arm_inertia
        return out

    @property
    def feedforward_arm(self) -> ArmDynamics:
        """The arm model of the feed-forward: identified when given, else the nominal one."""
        return self.identified_arm or self.dynamics.arm

    def reset(self) -> None:
        """Stateless."""


@dataclass
class SlidingModeController:
    """Sliding mode alone: constant diagonal inertia, no model feed-forward."""

    inertia_diagonal: NDArray[np.float64]
    gains: SlidingModeGains = field(default_factory=SlidingModeGains)

    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput:
        e, e_dot = _errors(state, reference)
        a_smc, _ = sliding_mode_acceleration(e, e_dot, self.gains)
        return ControlOutput(np.zeros(N), self.inertia_diagonal * a_smc)

    def reset(self) -> None:
        """Stateless."""


@dataclass
class PidController:
    kp: NDArray[np.float64]
    ki: NDArray[np.float64]
    kd: NDArray[np.float64]
    integral_limit: NDArray[np.float64]
    _integral: NDArray[np.float64] = field(default_factory=lambda: np.zeros(N))

    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput:
        e, e_dot = _errors(state, reference)
        bound = np.where(self.ki > 0, self.integral_limit / np.maximum(self.ki, 1e-12), 0.0)
        self._integral = np.clip(self._integral - e * dt, -bound, bound)
        return ControlOutput(np.zeros(N), -self.kp * e + self.ki * self._integral - self.kd * e_dot)

    def reset(self) -> None:
        self._integral = np.zeros(N)


def saturate(torque: NDArray[np.float64], limits: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """Clip to +-limits; also returns how many actuators were clipped."""
    clipped = np.clip(torque, -limits, limits)
    return clipped, int(np.count_nonzero(clipped != torque))
