"""Eq. 1 and Eq. 14-16 against hand-derived wheel patterns and the paper's printed matrix."""
from __future__ import annotations

import numpy as np
import pytest

from mobmanip_ros.core.errors import NonFiniteInputError
from mobmanip_ros.core.mecanum import MecanumKinematics, effective_wheel_rates, slip_ratio


def test_inverse_matrix_equals_paper_eq1_left(mecanum) -> None:
    # Eq. 1 (left), wheels A-D, with W = half track, L = half wheelbase.
    k = mecanum.half_track + mecanum.half_wheelbase
    paper = np.array([[1, -1, -k], [1, 1, -k], [1, -1, k], [1, 1, k]]) / mecanum.wheel_radius
    np.testing.assert_allclose(mecanum.inverse_matrix, paper, atol=1e-12)


def test_forward_matrix_is_corrected_eq1_right(mecanum) -> None:
    # Eq. 1 (right) with its third row divided by (W + L), the printed fourth row dropped.
    k = mecanum.half_track + mecanum.half_wheelbase
    corrected = mecanum.wheel_radius / 4 * np.array([[1, 1, 1, 1], [-1, 1, -1, 1], [-1 / k, -1 / k, 1 / k, 1 / k]])
    np.testing.assert_allclose(mecanum.forward_matrix, corrected, atol=1e-12)


def test_forward_after_inverse_is_identity(mecanum, rng) -> None:
    np.testing.assert_allclose(mecanum.forward_matrix @ mecanum.inverse_matrix, np.eye(3), atol=1e-12)
    for twist in rng.normal(size=(20, 3)):
        np.testing.assert_allclose(mecanum.body_twist(mecanum.wheel_rates(twist)), twist, atol=1e-12)


@pytest.mark.parametrize("pattern, twist", [
    # Hand-derived for X rollers, wheels FL, RL, RR, FR, rate u = 1 rad/s, R = radius, k = W + L.
    ((1, 1, 1, 1), lambda r, k: (r, 0, 0)),          # all forward: drive straight ahead
    ((-1, 1, -1, 1), lambda r, k: (0, r, 0)),        # diagonals opposed: strafe left
    ((-1, -1, 1, 1), lambda r, k: (0, 0, r / k)),    # left back, right forward: turn left (CCW)
    ((0, 1, 0, 1), lambda r, k: (r / 2, r / 2, 0)),  # one diagonal only: drive at 45 degrees
])
def test_wheel_patterns(mecanum, pattern, twist) -> None:
    k = mecanum.half_track + mecanum.half_wheelbase
    np.testing.assert_allclose(mecanum.body_twist(pattern), twist(mecanum.wheel_radius, k), atol=1e-12)


def test_inconsistent_wheel_rates_give_least_squares_twist(mecanum) -> None:
    # A single wheel spinning cannot be matched exactly: the twist is the least-squares fit.
    rates = np.array([1.0, 0.0, 0.0, 0.0])
    twist = mecanum.body_twist(rates)
    residual = mecanum.inverse_matrix @ twist - rates
    np.testing.assert_allclose(mecanum.inverse_matrix.T @ residual, 0.0, atol=1e-12)


def test_slip_ratio_eq14() -> None:
    r = 0.1
    s = slip_ratio([10.0, 10.0, -10.0, 0.0], [0.2, 1.0, -0.5, 0.0], r)
    np.testing.assert_allclose(s, [0.8, 0.0, -0.5, 0.0])
    assert np.all(np.abs(slip_ratio([1.0, -3.0], [5.0, 2.0], r)) <= 1.0)


def test_slip_reduces_transmitted_twist_eq15_16(mecanum) -> None:
    rates = mecanum.wheel_rates([0.5, 0.1, 0.2])
    np.testing.assert_allclose(mecanum.body_twist_with_slip(rates, [0.8] * 4), 0.2 * np.array([0.5, 0.1, 0.2]))
    np.testing.assert_allclose(effective_wheel_rates(rates, np.zeros(4)), rates)
    # A ground speed equal to the transmitted rolling speed means slip s by Eq. 14: the round trip closes.
    s = np.array([0.3, 0.0, 0.5, 0.1])
    ground = mecanum.wheel_radius * effective_wheel_rates(rates, s)
    np.testing.assert_allclose(slip_ratio(rates, ground, mecanum.wheel_radius), s, atol=1e-12)


def test_bad_inputs_rejected(mecanum) -> None:
    with pytest.raises(NonFiniteInputError):
        mecanum.body_twist([1.0, np.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="expected 3 values"):
        mecanum.wheel_rates([1.0, 2.0])
    with pytest.raises(ValueError, match="slip ratios"):
        effective_wheel_rates(np.ones(4), [1.5, 0, 0, 0])
    with pytest.raises(ValueError, match="wheel_radius"):
        MecanumKinematics(0.0, 0.4, 0.3)
