"""Dead reckoning (Eq. 2-3) against the closed-form circular arc and Euler convergence."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.core.errors import NonFiniteInputError
from mobmanip_ros.core.odometry import integrate_twist, integrate_wheel_increments, wrap_angle


def closed_form_arc(pose, twist, t):
    """Constant body twist: the body point moves on a circle about the instantaneous centre."""
    x, y, th = pose
    vx, vy, w = twist
    # Velocity in world at time s is R(th + w s) (vx, vy); integrate analytically.
    a0, a1 = th, th + w * t
    ix = (np.sin(a1) - np.sin(a0)) / w   # integral of cos
    iy = (np.cos(a0) - np.cos(a1)) / w   # integral of sin
    return np.array([x + vx * ix - vy * iy, y + vx * iy + vy * ix, wrap_angle(a1)])


@pytest.mark.parametrize("twist", [(0.5, 0.0, 0.3), (0.2, -0.4, -1.1), (0.0, 0.3, 2.0)])
def test_single_step_is_exact_for_constant_twist(twist) -> None:
    pose = np.array([1.0, -2.0, 0.7])
    for t in (0.01, 1.0, 5.0):
        np.testing.assert_allclose(integrate_twist(pose, twist, t), closed_form_arc(pose, twist, t), atol=1e-12)


def test_straight_line_limit() -> None:
    np.testing.assert_allclose(integrate_twist([0, 0, np.pi / 2], [1.0, 0.0, 0.0], 2.0), [0, 2.0, np.pi / 2],
                               atol=1e-12)


def test_paper_euler_steps_converge_to_the_exact_arc() -> None:
    # Eq. 2 as printed is forward Euler; refined, it converges (first order) to the exact step.
    pose0, twist, t = np.array([0.0, 0.0, 0.2]), np.array([0.4, 0.1, 0.8]), 3.0
    exact = integrate_twist(pose0, twist, t)
    errors = []
    for n in (100, 1000):
        x, y, th = pose0
        dt = t / n
        for _ in range(n):
            th = th + twist[2] * dt
            x += twist[0] * dt * np.cos(th) - twist[1] * dt * np.sin(th)
            y += twist[0] * dt * np.sin(th) + twist[1] * dt * np.cos(th)
        errors.append(np.linalg.norm([x - exact[0], y - exact[1]]))
    assert errors[1] < errors[0] / 8


def test_wheel_increments_close_a_circle(mecanum) -> None:
    # Driving a full circle in 1000 encoder increments returns to the start.
    twist = np.array([0.5, 0.0, 0.5])
    increments = mecanum.wheel_rates(twist) * (2 * np.pi / 0.5) / 1000
    pose = np.zeros(3)
    for _ in range(1000):
        pose = integrate_wheel_increments(pose, increments, mecanum)
    np.testing.assert_allclose(pose, [0, 0, 0], atol=1e-9)


def test_rejects_bad_input() -> None:
    with pytest.raises(NonFiniteInputError):
        integrate_twist([0, 0, 0], [np.inf, 0, 0], 0.1)
    with pytest.raises(ValueError, match="dt"):
        integrate_twist([0, 0, 0], [0, 0, 0], -0.1)
