"""Dead reckoning of the platform pose (paper Eq. 2-3), integrated exactly.

The pose is ``(x, y, yaw)`` of ``base_link`` in ``odom``. Eq. 2 is a forward
Euler step; here a step applies the SE(2) exponential of the body
displacement, which is exact when the body twist is constant over the step
(the platform then drives a circular arc) and equals Eq. 2 to first order.
The exponential is written in closed form (with its series near zero turn);
tests check it against the analytic arc.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.mecanum import MecanumKinematics


def wrap_angle(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def apply_body_displacement(pose: ArrayLike, displacement: ArrayLike) -> NDArray[np.float64]:
    """Pose after moving by body-frame displacement (dx, dy, dyaw) along a constant-twist arc.

    This is ``pose * exp(displacement)`` on SE(2) (Eq. 3 with the rotation the
    right way round): the body moves along the chord of the arc, V(dyaw) (dx, dy).
    """
    return np.array(arc_step(*finite_vector("pose", pose, 3), *finite_vector("displacement", displacement, 3)))


def arc_step(x: float, y: float, yaw: float, dx: float, dy: float, dyaw: float) -> tuple[float, float, float]:
    """``apply_body_displacement`` on finite scalars (no checks: the planner's own state, every period)."""
    if abs(dyaw) < 1e-6:        # series of sin(a)/a and (1 - cos(a))/a
        a, b = 1.0 - dyaw * dyaw / 6.0, dyaw / 2.0
    else:
        a, b = math.sin(dyaw) / dyaw, (1.0 - math.cos(dyaw)) / dyaw
    tx, ty = a * dx - b * dy, b * dx + a * dy
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * tx - s * ty, y + s * tx + c * ty, wrap_angle(yaw + dyaw)


def integrate_twist(pose: ArrayLike, twist: ArrayLike, dt: float) -> NDArray[np.float64]:
    """Eq. 2: pose after holding body twist (v_x, v_y, omega) for ``dt`` seconds (exact arc)."""
    if not np.isfinite(dt) or dt < 0:
        raise ValueError(f"dt must be finite and >= 0, got {dt}")
    return apply_body_displacement(pose, finite_vector("twist", twist, 3) * dt)


def integrate_wheel_increments(
    pose: ArrayLike, wheel_angle_increments: ArrayLike, kinematics: MecanumKinematics
) -> NDArray[np.float64]:
    """Dead reckoning from encoder deltas: body displacement = J_c @ delta_theta, then the exact arc.

    Independent of the step's duration: only the wheel angle increments (rad, A-D) matter.
    """
    return apply_body_displacement(pose, kinematics.body_twist(wheel_angle_increments))
