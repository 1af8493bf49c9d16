"""Checks shared by the validated data classes; each raises :class:`InputError` naming the key."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .errors import InputError

__all__ = [
    "finite",
    "integer",
    "non_negative",
    "one_of",
    "positive",
    "string",
    "unit_vector",
    "vector3",
]


def _number(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InputError(key, f"must be a number; instead received {value!r}")
    return float(value)


def finite(key: str, value: object) -> float:
    """``value`` as a float; it must be a finite number."""
    x = _number(key, value)
    if not math.isfinite(x):
        raise InputError(key, f"must be finite; instead received {value!r}")
    return x


def positive(key: str, value: object) -> float:
    """``value`` as a float; it must be finite and > 0."""
    x = finite(key, value)
    if x <= 0.0:
        raise InputError(key, f"must be > 0; instead received {value!r}")
    return x


def non_negative(key: str, value: object) -> float:
    """``value`` as a float; it must be finite and >= 0."""
    x = finite(key, value)
    if x < 0.0:
        raise InputError(key, f"must be >= 0; instead received {value!r}")
    return x


def integer(key: str, value: object, minimum: int) -> int:
    """``value`` as an int; it must be an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise InputError(key, f"must be an integer; instead received {value!r}")
    if value < minimum:
        raise InputError(key, f"must be >= {minimum}; instead received {value!r}")
    return int(value)


def string(key: str, value: object) -> str:
    """``value``; it must be a string."""
    if not isinstance(value, str):
        raise InputError(key, f"must be a string; instead received {value!r}")
    return value


def vector3(key: str, value: object) -> tuple[float, float, float]:
    """``value`` as a 3-tuple of finite floats."""
    if isinstance(value, str | bytes) or not isinstance(value, Sequence | np.ndarray):
        raise InputError(key, f"must be a list of 3 numbers; instead received {value!r}")
    items = list(value)
    if len(items) != 3:
        raise InputError(key, f"must have 3 components; instead received {len(items)}")
    x, y, z = (finite(f"{key}[{i}]", v) for i, v in enumerate(items))
    return (x, y, z)


def unit_vector(key: str, value: object) -> tuple[float, float, float]:
    """``value`` normalized to unit length; it must have a finite, non-zero length."""
    v = np.asarray(vector3(key, value))
    norm = float(np.linalg.norm(v))
    if not norm > 1e-12 or not math.isfinite(norm):
        raise InputError(key, f"must be a non-zero direction; instead received {list(value)!r}")
    u = v / norm
    return (float(u[0]), float(u[1]), float(u[2]))


def one_of(key: str, value: object, other_key: str, other: object) -> str:
    """Which of two alternative values is given (exactly one must be, the other being None):
    ``key`` or ``other_key``; e.g. a remanence or a moment."""
    if value is not None and other is not None:
        raise InputError(other_key, f"give {key} or {other_key}, not both")
    if value is None and other is None:
        raise InputError(key, f"missing (or give {other_key})")
    return key if value is not None else other_key
