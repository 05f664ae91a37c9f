"""Torque controllers of the 10 actuators behind one interface: Hybrid (§4.2), plain SMC and PID.

* ``hybrid``: tau = tau_ff + M(q) a_smc. The feed-forward is the model of Eq. 11
  along the reference, arm H(q) q_dd_d + C(q, q_dot) q_dot_d + G(q) (+ friction
  when the model has it) and wheels Eq. 10, from the nominal model or an
  identified one; a_smc is the sliding-mode acceleration of ``sliding_mode``;
  M is the nominal block-diagonal inertia of Eq. 11 (always positive definite), or, as an extension
  (``core.coupled_inertia``), the whole body's coupled actuator-space inertia.
* ``smc``: the same sliding-mode law with no model: tau = M0 a_smc with M0 the
  constant diagonal of the inertia at the start pose (no feed-forward, no gravity).
* ``pid``: tau = K_p e + K_i int(e) + K_d e_dot per actuator
  (anti-windup: the integral is clamped to ``integral_limit`` N m / K_i), e_dot optionally low-passed
  (``derivative_filter``) and the model's feed-forward optionally added (``ModelFeedforward``: §5's
  "PID + feed-forward", the fair baseline for a hybrid law whose sliding mode no longer switches).
Built by ``controller_settings.build_controller``, plain SMC and the PID scale their wheel torque along the
wheels' internal mode to its inertia (``dynamics.WheelInternalMode``): per-wheel gains are ten times too
stiff there.
All return the torque split into feed-forward and feedback parts for logging
(Fig. 12-13 of the paper), before saturation; ``saturate`` clips to the limits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from mobmanip_ros.core.coupled_inertia import CoupledInertia
from mobmanip_ros.core.dynamics import ArmDynamics, CombinedDynamics, WheelInternalMode
from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.sliding_mode import (
    ErrorRateFilter,
    SlidingModeGains,
    SurfaceIntegral,
    sliding_mode_acceleration,
)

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

    def shifted(self, tau: float | NDArray[np.float64]) -> ActuatorReference:
        """The reference ``tau`` s later (earlier if negative; one value, or one per actuator), at constant
        acceleration: a reference stamped for another instant than the measurement it is compared with, brought
        to the measurement's."""
        return ActuatorReference(self.position + self.velocity * tau + 0.5 * self.acceleration * tau * tau,
                                 self.velocity + self.acceleration * tau, self.acceleration)


@dataclass(frozen=True)
class ControlOutput:
    feedforward: NDArray[np.float64]
    feedback: NDArray[np.float64]

    @property
    def torque(self) -> NDArray[np.float64]:
        return self.feedforward + self.feedback


class Controller(Protocol):
    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput: ...

    def held_torque(self, position: NDArray[np.float64]) -> NDArray[np.float64]: ...

    def reset(self) -> None: ...

    def resume(self) -> None: ...


def _sliding_acceleration(e: NDArray[np.float64], e_dot: NDArray[np.float64], gains: SlidingModeGains,
                          integral: SurfaceIntegral, rate_filter: ErrorRateFilter, dt: float,
                          inertia_diagonal: NDArray[np.float64]) -> NDArray[np.float64]:
    """Eq. 44's commanded acceleration on the (filtered, if ``gains`` say so) error rate, less the surface
    integral's when ``gains`` turn it on."""
    a_smc, s = sliding_mode_acceleration(e, rate_filter(e_dot, gains.error_rate_filter, dt), gains)
    return a_smc - integral.acceleration(s, gains, dt, inertia_diagonal) if gains.integral_gain > 0 else a_smc


def _through_wheel_mode(mode: WheelInternalMode | None, torque: NDArray[np.float64]) -> NDArray[np.float64]:
    """``torque`` (a new array of N, changed in place) with its wheel part scaled on ``mode``, if any."""
    return torque if mode is None else mode.apply_to_actuators(torque)


def _errors(state: ActuatorState, reference: ActuatorReference
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(q, q_dot, q_dot_d, e, e_dot) as float vectors of N; ``ValueError`` naming the input that is not N finite
    values. One check of the differences stands for four (a difference is finite only if both sides are); the
    per-input checks run only when it fails, to name the culprit (or to pass what was an overflow)."""
    q, v = np.asarray(state.position, dtype=float), np.asarray(state.velocity, dtype=float)
    q_d, v_d = np.asarray(reference.position, dtype=float), np.asarray(reference.velocity, dtype=float)
    if q.shape == v.shape == q_d.shape == v_d.shape == (N,):
        e, e_dot = q - q_d, v - v_d
        if math.isfinite(e @ e + e_dot @ e_dot):      # NaN or inf anywhere makes this sum of squares so
            return q, v, v_d, e, e_dot
    q, v = finite_vector("measured position", q, N), finite_vector("measured velocity", v, N)
    q_d, v_d = finite_vector("reference position", q_d, N), finite_vector("reference velocity", v_d, N)
    return q, v, v_d, q - q_d, v - v_d


def model_feedforward(model: CombinedDynamics, arm: ArmDynamics, q: NDArray, v: NDArray, v_d: NDArray,
                      a_d: NDArray) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Fig. 5's feed-forward along the reference, H(q) q_dd_d + C(q, q_dot) q_dot_d + G(q) (Eq. 11, ``arm``'s
    parameters for the arm), and that inertia H(q)."""
    q_arm = q[4:]
    inertia = model.mass_matrix_unchecked(q_arm, arm)
    return inertia @ a_d + model.bias_unchecked(q_arm, v[4:], v_d, arm), inertia


@dataclass
class ModelFeedforward:
    """The model's feed-forward for a law without one of its own (the PID of §5's "PID + feed-forward" row):
    ``model_feedforward`` of ``dynamics``, with ``identified_arm`` for the arm when given."""

    dynamics: CombinedDynamics
    identified_arm: ArmDynamics | None = None

    def __call__(self, state: ActuatorState, reference: ActuatorReference) -> NDArray[np.float64]:
        q, v, v_d = (np.asarray(x, dtype=float) for x in (state.position, state.velocity, reference.velocity))
        a_d = finite_vector("reference acceleration", reference.acceleration, N)
        return model_feedforward(self.dynamics, self.identified_arm or self.dynamics.arm, q, v, v_d, a_d)[0]


@dataclass
class HybridController:
    """Dynamic feed-forward plus sliding mode (paper Fig. 5)."""

    dynamics: CombinedDynamics
    gains: SlidingModeGains = field(default_factory=SlidingModeGains)
    identified_arm: ArmDynamics | None = None
    coupled_inertia: CoupledInertia | None = None     # the feedback's inertia; None: Eq. 11's
    integral: SurfaceIntegral = field(default_factory=lambda: SurfaceIntegral(np.zeros(N)))
    rate_filter: ErrorRateFilter = field(default_factory=ErrorRateFilter)

    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput:
        q, v, v_d, e, e_dot = _errors(state, reference)
        a_d = np.asarray(reference.acceleration, dtype=float)
        if not (a_d.shape == (N,) and math.isfinite(a_d @ a_d)):
            a_d = finite_vector("reference acceleration", a_d, N)
        q_arm = q[4:]
        feedforward, inertia = model_feedforward(self.dynamics, self.feedforward_arm, q, v, v_d, a_d)
        nominal = self._feedback_inertia(q_arm, inertia)
        a_smc = _sliding_acceleration(e, e_dot, self.gains, self.integral, self.rate_filter, dt, np.diag(nominal))
        return ControlOutput(feedforward, nominal @ a_smc)

    def _feedback_inertia(self, q_arm: NDArray[np.float64], feedforward_inertia: NDArray[np.float64] | None = None
                          ) -> NDArray[np.float64]:
        """The inertia scaling the sliding-mode acceleration: the coupled one, or Eq. 11's nominal one (with the
        nominal feed-forward, ``feedforward_inertia``, the feed-forward's own matrix, when given)."""
        if self.coupled_inertia is not None:
            return self.coupled_inertia.matrix_unchecked(q_arm)
        if feedforward_inertia is not None and self.feedforward_arm is self.dynamics.arm:
            return feedforward_inertia
        return self.dynamics.mass_matrix_unchecked(q_arm)

    def held_torque(self, position: NDArray[np.float64]) -> NDArray[np.float64]:
        """The torque the surface integral holds now, at the actuator ``position`` (10), frozen: what a hold
        keeps applying so that leaving the law drops nothing."""
        nominal = self._feedback_inertia(np.asarray(position, dtype=float)[4:])
        return -(nominal @ (self.gains.integral_gain * self.integral.sigma))

    @property
    def feedforward_arm(self) -> ArmDynamics:
        """The arm model of the feed-forward: identified when given, else the nominal one."""
        return self.identified_arm or self.dynamics.arm

    def reset(self) -> None:
        """The surface integral back to 0 and the rate filter restarted (a new activation starts from the law
        alone)."""
        self.integral.reset()
        self.rate_filter.restart()

    def resume(self) -> None:
        """The law runs again after periods it did not (a hold): the rate filter restarts from the measurement,
        the integral keeps what it holds."""
        self.rate_filter.restart()


@dataclass
class SlidingModeController:
    """Sliding mode alone: constant diagonal inertia, no model feed-forward. With ``wheel_internal_mode`` the
    wheels' torque along the mode that moves only them is scaled to that mode's inertia (a wheel's diagonal
    entry is 11x it: unscaled, the law saturates the wheels against each other)."""

    inertia_diagonal: NDArray[np.float64]
    gains: SlidingModeGains = field(default_factory=SlidingModeGains)
    integral: SurfaceIntegral = field(default_factory=lambda: SurfaceIntegral(np.zeros(N)))
    rate_filter: ErrorRateFilter = field(default_factory=ErrorRateFilter)
    wheel_internal_mode: WheelInternalMode | None = None

    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput:
        e, e_dot = _errors(state, reference)[3:]
        a_smc = _sliding_acceleration(e, e_dot, self.gains, self.integral, self.rate_filter, dt, self.inertia_diagonal)
        return ControlOutput(np.zeros(N), _through_wheel_mode(self.wheel_internal_mode, self.inertia_diagonal * a_smc))

    def held_torque(self, position: NDArray[np.float64]) -> NDArray[np.float64]:
        """The torque the surface integral holds now (see ``HybridController.held_torque``)."""
        return _through_wheel_mode(self.wheel_internal_mode,
                                   -self.inertia_diagonal * (self.gains.integral_gain * self.integral.sigma))

    def reset(self) -> None:
        """The surface integral back to 0 and the rate filter restarted."""
        self.integral.reset()
        self.rate_filter.restart()

    def resume(self) -> None:
        """See ``HybridController.resume``."""
        self.rate_filter.restart()


@dataclass
class PidController:
    """A PID per actuator (gains per actuator, N m per rad, per rad s, per rad/s). With ``wheel_internal_mode``
    the wheels' torque along the mode that moves only the wheels is scaled to its inertia (``WheelInternalMode``);
    every wheel torque that moves the platform is the per-wheel PID's."""

    kp: NDArray[np.float64]
    ki: NDArray[np.float64]
    kd: NDArray[np.float64]
    integral_limit: NDArray[np.float64]
    wheel_internal_mode: WheelInternalMode | None = None
    derivative_filter: float = 0.0          # s, first-order low-pass on e_dot for the K_d term; 0: none
    feedforward: ModelFeedforward | None = None     # the model's feed-forward added ("PID + feed-forward")
    _integral: NDArray[np.float64] = field(default_factory=lambda: np.zeros(N))
    _rate: ErrorRateFilter = field(default_factory=ErrorRateFilter)

    def compute(self, state: ActuatorState, reference: ActuatorReference, dt: float) -> ControlOutput:
        e, e_dot = _errors(state, reference)[3:]
        bound = np.where(self.ki > 0, self.integral_limit / np.maximum(self.ki, 1e-12), 0.0)
        self._integral = np.minimum(np.maximum(self._integral - e * dt, -bound), bound)
        torque = -self.kp * e + self.ki * self._integral - self.kd * self._rate(e_dot, self.derivative_filter, dt)
        feedforward = np.zeros(N) if self.feedforward is None else self.feedforward(state, reference)
        return ControlOutput(feedforward, _through_wheel_mode(self.wheel_internal_mode, torque))

    def held_torque(self, position: NDArray[np.float64]) -> NDArray[np.float64]:
        """The torque the integral holds now."""
        return _through_wheel_mode(self.wheel_internal_mode, self.ki * self._integral)

    def reset(self) -> None:
        self._integral = np.zeros(N)
        self._rate.restart()

    def resume(self) -> None:
        """After periods it did not run (a hold): the integral keeps what it holds; the derivative's filter
        restarts from the next measured rate, not from the one before the hold."""
        self._rate.restart()

    def retune(self, kp: NDArray[np.float64], ki: NDArray[np.float64], kd: NDArray[np.float64],
               integral_limit: NDArray[np.float64], derivative_filter: float | None = None) -> None:
        """New gains, bumpless: the integral is rescaled so that K_i times it (the torque it holds, e.g. a
        payload's) is the same before and after, clamped to the new limit. ``ValueError`` for a K_i of 0 where
        the integral holds a torque: that torque would drop in one period."""
        held = np.clip(self.ki * self._integral, -integral_limit, integral_limit)
        dropped = (ki <= 0) & (np.abs(held) > 1e-9)
        if dropped.any():
            raise ValueError(f"K_i 0 on actuator(s) {np.flatnonzero(dropped).tolist()} would drop the "
                             f"{np.abs(held[dropped]).max():.3g} N m their integral holds at once")
        self.kp, self.ki, self.kd, self.integral_limit = kp, ki, kd, integral_limit
        self._integral = np.divide(held, ki, out=np.zeros_like(held), where=ki > 0)
        if derivative_filter is not None:       # the filter's state is kept: its output does not step
            self.derivative_filter = derivative_filter


def saturate(torque: NDArray[np.float64], limits: NDArray[np.float64]) -> tuple[NDArray[np.float64], int]:
    """Clip to +-limits; also returns how many actuators were clipped."""
    clipped = np.clip(torque, -limits, limits)
    return clipped, int(np.count_nonzero(clipped != torque))
