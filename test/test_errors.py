"""The core's input guard: ``finite_vector`` takes finite vectors and refuses NaN and inf, short or long."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mobmanip_ros.core.errors import NonFiniteInputError, finite_vector


@pytest.mark.parametrize("values", [[1e308, 1e308], [-1.7976931348623157e308, -1e308, 3.0], [0.5] * 40, []])
def test_finite_values_pass_even_where_their_sum_overflows(values) -> None:
    assert finite_vector("x", values).tolist() == values


@pytest.mark.parametrize("values", [[1.0, math.nan], [math.inf, -math.inf], [1e308, 1e308, math.nan],
                                    [0.5] * 40 + [math.inf]])
def test_nan_and_inf_are_refused_by_name(values) -> None:
    with pytest.raises(NonFiniteInputError, match="x contains NaN or inf"):
        finite_vector("x", np.array(values))
