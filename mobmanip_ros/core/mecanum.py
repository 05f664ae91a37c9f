"""Mecanum wheel kinematics (paper Eq. 1) and wheel slip (Eq. 13-16).

Conventions
-----------
* Wheel order A-D = front-left, rear-left, rear-right, front-right
  (counter-clockwise seen from above), the order of Eq. 1's rows.
* Rollers in the X (O-) arrangement: seen from above, the rollers touching the
  floor form an X. Roller sign sigma per wheel: A -1, B +1, C -1, D +1.
* A positive wheel rate rolls that wheel towards +x of ``base_link``.
* ``L`` = half wheelbase (x distance of each contact point from the centre),
  ``W`` = half track (y distance). Eq. 1 holds with these half-distances.
* Body twist ``(v_x, v_y, omega)`` is expressed in ``base_link`` (REP 103).

A wheel at contact point ``(p_x, p_y)`` rolls at ``R*theta_dot = v_cx + sigma*v_cy``
where ``v_c = (v_x - omega*p_y, v_y + omega*p_x)`` is its contact-point velocity
(the component along the free roller does not load the wheel). That derivation
gives the inverse matrix below; the forward matrix is its exact left inverse.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobmanip_ros.core.errors import finite_vector

ROLLER_SIGN = np.array([-1.0, 1.0, -1.0, 1.0])
"""sigma of wheels A-D for the X roller arrangement."""

CONTACT_SIGN = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
"""Signs of (p_x, p_y) of wheels A-D: front-left, rear-left, rear-right, front-right."""


@dataclass(frozen=True)
class MecanumKinematics:
    """Wheel-rate <-> body-twist maps of Eq. 1 for wheel radius R, half wheelbase L, half track W."""

    wheel_radius: float
    half_wheelbase: float
    half_track: float

    def __post_init__(self) -> None:
        for name in ("wheel_radius", "half_wheelbase", "half_track"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"MecanumKinematics.{name} must be finite and > 0, got {value}")
        contact = CONTACT_SIGN * np.array([self.half_wheelbase, self.half_track])
        rows = np.column_stack([
            np.ones(4),
            ROLLER_SIGN,
            ROLLER_SIGN * contact[:, 0] - contact[:, 1],
        ])
        inverse = rows / self.wheel_radius
        object.__setattr__(self, "_inverse", inverse)
        object.__setattr__(self, "_forward", np.linalg.pinv(inverse))

    @property
    def inverse_matrix(self) -> NDArray[np.float64]:
        """4x3 matrix of Eq. 1 (left): wheel rates = M @ (v_x, v_y, omega)."""
        return self._inverse.copy()  # type: ignore[attr-defined]

    @property
    def forward_matrix(self) -> NDArray[np.float64]:
        """3x4 matrix J_c of Eq. 1 (right) and Eq. 13: body twist = J_c @ wheel rates.

        Equals (R/4) [[1,1,1,1], [-1,1,-1,1], [-1,-1,1,1]/(W+L)]: the least-squares
        inverse of the 4x3 map (the paper prints the third row without 1/(W+L)).
        """
        return self._forward.copy()  # type: ignore[attr-defined]

    def wheel_rates(self, twist: ArrayLike) -> NDArray[np.float64]:
        """Wheel angular rates (rad/s, A-D) producing body twist (v_x, v_y, omega)."""
        return self._inverse @ finite_vector("twist", twist, 3)  # type: ignore[attr-defined]

    def body_twist(self, wheel_rates: ArrayLike) -> NDArray[np.float64]:
        """Body twist (v_x m/s, v_y m/s, omega rad/s) from wheel rates (least squares if inconsistent)."""
        return self._forward @ finite_vector("wheel_rates", wheel_rates, 4)  # type: ignore[attr-defined]

    def body_twist_with_slip(self, wheel_rates: ArrayLike, slip: ArrayLike) -> NDArray[np.float64]:
        """Eq. 16: the twist the platform really makes when wheels slip by ratios ``slip``."""
        return self.body_twist(effective_wheel_rates(wheel_rates, slip))

    def ground_speeds(self, twist: ArrayLike) -> NDArray[np.float64]:
        """V_si of Eq. 14: rolling-direction ground speed (m/s) at each wheel for a body twist."""
        return self.wheel_rates(twist) * self.wheel_radius


def slip_ratio(wheel_rates: ArrayLike, ground_speeds: ArrayLike, wheel_radius: float) -> NDArray[np.float64]:
    """Eq. 14: s_i = (R*theta_i - V_si) / max(|R*theta_i|, |V_si|), 0 where both vanish.

    Positive when the wheel spins faster than the ground moves under it (traction
    slip), negative when it is dragged (skid); |s_i| <= 1. Magnitudes in the
    denominator make the ratio valid for reversing wheels too; a wheel turning
    against the ground's motion is clipped to full slip (+-1), the paper's range.
    """
    rolled = wheel_radius * finite_vector("wheel_rates", wheel_rates)
    ground = finite_vector("ground_speeds", ground_speeds, rolled.size)
    scale = np.maximum(np.abs(rolled), np.abs(ground))
    out = np.zeros_like(rolled)
    moving = scale > 1e-12
    out[moving] = (rolled[moving] - ground[moving]) / scale[moving]
    return np.clip(out, -1.0, 1.0)


def effective_wheel_rates(wheel_rates: ArrayLike, slip: ArrayLike) -> NDArray[np.float64]:
    """Eq. 15 with Eq. 14's sign: theta_s = (E - S) theta_c, S = diag(s_i).

    The paper prints (E + S); with s_i defined by Eq. 14 a wheel with slip
    ratio s transmits (1 - s) of its rolling speed, so the sign is minus.
    """
    rates = finite_vector("wheel_rates", wheel_rates, 4)
    s = finite_vector("slip", slip, 4)
    if np.any(np.abs(s) > 1.0):
        raise ValueError(f"slip ratios must lie in [-1, 1], got {s.tolist()}")
    return (1.0 - s) * rates
