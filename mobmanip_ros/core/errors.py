"""Exceptions and input guards shared by the core."""
from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

T = TypeVar("T")


class ConfigError(ValueError):
    """A configuration value is missing, malformed or non-physical; the message names its key."""


class NonFiniteInputError(ValueError):
    """A state or command given to the core contains NaN or infinity."""


def finite_vector(name: str, value: ArrayLike, size: int | None = None) -> NDArray[np.float64]:
    """Return ``value`` as a float vector, refusing NaN/inf and a wrong length."""
    array = np.asarray(value, dtype=float).reshape(-1)
    if size is not None and array.size != size:
        raise ValueError(f"{name}: expected {size} values, got {array.size}")
    # A sum of floats is finite iff every term is (or it overflowed, hence the second check): on the hot paths'
    # short vectors a fifth of the cost of np.isfinite.
    if not ((array.size <= _SHORT and math.isfinite(sum(array.tolist()))) or np.isfinite(array).all()):
        raise NonFiniteInputError(f"{name} contains NaN or inf: {array.tolist()}")
    return array


_SHORT = 32
"""Vectors up to this size are checked through a sum of floats."""


def load_yaml_config(path: str | Path, what: str, parse: Callable[[Any], T]) -> T:
    """Read a YAML file and ``parse`` it; every failure is a ``ConfigError`` that names the file."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read {what}: {exc}") from exc
    try:
        return parse(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
