"""Exceptions and input guards shared by the core."""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


class ConfigError(ValueError):
    """A configuration value is missing, malformed or non-physical; the message names its key."""


class NonFiniteInputError(ValueError):
    """A state or command given to the core contains NaN or infinity."""


def finite_vector(name: str, value: ArrayLike, size: int | None = None) -> NDArray[np.float64]:
    """Return ``value`` as a float vector, refusing NaN/inf and a wrong length."""
    array = np.asarray(value, dtype=float).reshape(-1)
    if size is not None and array.size != size:
        raise ValueError(f"{name}: expected {size} values, got {array.size}")
    if not np.all(np.isfinite(array)):
        raise NonFiniteInputError(f"{name} contains NaN or inf: {array.tolist()}")
    return array
