"""Dead reckoning of the platform pose (paper Eq. 2-3), integrated exactly.

The pose is ``(x, y, yaw)`` of ``base_link`` in ``odom``. Eq. 2 is a forward
Euler step; here a step applies the SE(2) exponential of the body
displacement, which is exact when the body twist is constant over the step
(the platform then drives a circular arc) and equals Eq. 2 to first order.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from mobmanip_ros.core.errors import finite_vector
from mobmanip_ros.core.mecanum import MecanumKinematics


def wrap_angle(angle: float) -> float:
    """Angle wrapped to (-pi, pi]."""
    return float(np.arctan2(np.sin(angle), np.cos(angle)))


def apply_body_displacement(pose: ArrayLike, displacement: ArrayLike) -> NDArray[np.float64]:
    """Pose after moving by body-frame displacement (dx, dy, dyaw) along a constant-twist arc.

    This is ``pose * exp(displacement)`` on SE(2) (Eq. 3 with the rotation the
    right way round), computed with pinocchio's SE(3) exponential.
    """
    x, y, yaw = finite_vector("pose", pose, 3)
    dx, dy, dyaw = finite_vector("displacement", displacement, 3)
    local = pin.exp6(pin.Motion(np.array([dx, dy, 0.0]), np.array([0.0, 0.0, dyaw])))
    c, s = np.cos(yaw), np.sin(yaw)
    tx, ty = local.translation[0], local.translation[1]
    return np.array([x + c * tx - s * ty, y + s * tx + c * ty, wrap_angle(yaw + dyaw)])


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
