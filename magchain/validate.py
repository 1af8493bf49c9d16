"""Checks shared by the validated data classes; each raises :class:`InputError` naming the key.

Besides the type checks (:func:`finite`, :func:`vector3`, ...), every physical value has a range
in which it means something: :data:`RANGES` holds one :class:`Quantity` per kind of value (a
size, a modulus, a flux density, ...), and :func:`in_range`, :func:`vector_in_range` and
:func:`count` check a value against its kind. A value outside its range (a 1e300 m sphere, a
1e-300 m magnet) is bad input: it would overflow, underflow or hang the solvers long before it
described a robot. The limits are generous (they bound what is physical, not what is typical);
new tables of the scene format reuse the same kinds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import InputError

__all__ = [
    "RANGES",
    "Quantity",
    "count",
    "finite",
    "in_range",
    "integer",
    "non_negative",
    "one_of",
    "positive",
    "positive_in_range",
    "string",
    "unit_vector",
    "vector3",
    "vector_in_range",
]


@dataclass(frozen=True)
class Quantity:
    """The meaningful range of one kind of value.

    Attributes
    ----------
    what : str
        What the value is, for the error message (e.g. ``"a size"``).
    unit : str
        SI unit of the value (``""`` for a pure number).
    low, high : float
        Inclusive bounds.
    zero : bool
        0 is accepted too (it means "none", e.g. no skin, no mass), even when ``low`` > 0.
    """

    what: str
    unit: str
    low: float
    high: float
    zero: bool = False

    def describe(self) -> str:
        """The range in words, e.g. ``"a size between 1e-06 and 10 m"``."""
        unit = f" {self.unit}" if self.unit else ""
        text = f"{self.what} between {self.low:g} and {self.high:g}{unit}"
        return f"0 or {text}" if self.zero and self.low > 0.0 else text


RANGES: dict[str, Quantity] = {
    "size": Quantity("a size", "m", 1e-6, 10.0),
    "thickness": Quantity("a thickness", "m", 1e-7, 1.0, zero=True),
    "coordinate": Quantity("a coordinate", "m", -100.0, 100.0),
    "distance": Quantity("a distance", "m", 1e-6, 100.0),
    "path_length": Quantity("a path length", "m", 1e-6, 100.0, zero=True),
    "modulus": Quantity("a Young's modulus", "Pa", 1.0, 1e12),
    "skin_modulus": Quantity("a Young's modulus", "Pa", 1.0, 1e12, zero=True),
    "flux_density": Quantity("a flux density", "T", 0.0, 50.0),
    "remanence": Quantity("a remanence", "T", 1e-6, 3.0),
    "moment": Quantity("a dipole moment", "A m²", 1e-20, 1e10),
    "moment_per_length": Quantity("a moment per length", "A m", 1e-15, 1e10),
    "mass": Quantity("a mass", "kg", 0.0, 100.0),
    "mass_per_length": Quantity("a linear density", "kg/m", 0.0, 1e3),
    "acceleration": Quantity("an acceleration", "m/s²", -1e3, 1e3),
    "length_tolerance": Quantity("a length tolerance", "m", 1e-12, 1.0),
    "regularization": Quantity("a weight", "", 0.0, 1e6),
    "angle_step": Quantity("an angle step", "deg", 0.1, 90.0),
    "spheres": Quantity("a number of spheres", "", 2, 10_000),
    "steps": Quantity("a number of steps", "", 1, 100_000),
    "lengths": Quantity("a number of lengths", "", 1, 1_000),
}
"""Kind of value -> its meaningful range. Sizes, coordinates and distances in m (the chain is
clamped within 100 m of the origin and the magnet is within 100 m of it), moduli in Pa (1 Pa, a
very soft gel, to 1 TPa, diamond), flux densities in T (50 T exceeds every laboratory magnet),
remanences in T (3 T exceeds every permanent magnet), accelerations in m/s² per component."""


def _number(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InputError(key, f"must be a number; instead received {value!r}")
    try:
        return float(value)
    except OverflowError:  # an int beyond the float range
        raise InputError(key, f"must be finite; instead received {value!r}") from None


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


def in_range(key: str, value: object, kind: str) -> float:
    """``value`` as a float; it must be finite and in the range of ``kind`` (:data:`RANGES`)."""
    x = finite(key, value)
    q = RANGES[kind]
    if q.zero and x == 0.0:
        return 0.0
    if not q.low <= x <= q.high:
        raise InputError(key, f"must be {q.describe()}; instead received {value!r}")
    return x


def positive_in_range(key: str, value: object, kind: str = "size") -> float:
    """``value`` as a float > 0 (the message of :func:`positive`) in the range of ``kind``."""
    return in_range(key, positive(key, value), kind)


def vector_in_range(key: str, value: object, kind: str) -> tuple[float, float, float]:
    """``value`` as a 3-tuple; every component in the range of ``kind`` (named ``key[i]``)."""
    v = vector3(key, value)
    for i, c in enumerate(v):
        in_range(f"{key}[{i}]", c, kind)
    return v


def count(key: str, value: object, kind: str) -> int:
    """``value`` as an int in the range of ``kind`` (:data:`RANGES`)."""
    q = RANGES[kind]
    n = integer(key, value, int(q.low))
    if n > q.high:
        raise InputError(key, f"must be {q.describe()}; instead received {value!r}")
    return n


LARGE_LIMITS = {"spheres": 50, "steps": 1_000, "targets": 1_000, "solves": 20_000}
"""Problem sizes above which a command refuses to start without ``--large``: a 50-sphere
chain takes over a minute to build and solve five steps (the time grows with n², all pairs);
1,000 steps or targets and 20,000 workspace solves (the shipped comparison has 960) take hours
on a laptop."""


def check_size(key: str, value: int, kind: str, allow_large: bool) -> None:
    """Refuse a problem of ``value`` (spheres, steps, targets, sweeps) above
    :data:`LARGE_LIMITS` unless ``allow_large``: InputError naming ``key`` and ``--large``."""
    limit = LARGE_LIMITS[kind]
    if value > limit and not allow_large:
        raise InputError(
            key,
            f"{value} {kind} is a large problem (more than {limit}); it may run for hours: "
            "pass --large to run it anyway",
        )


def check_scene_size(scene: object, allow_large: bool, targets: int = 0) -> None:
    """:func:`check_size` of a scene's sphere count (ball chains), step count and ``targets``
    (planning); keys as in the scene file (``robot.spheres``, ``steps``) and ``--targets``."""
    robot = getattr(scene, "robot", None)
    if getattr(robot, "design", None) == "ball_chain":
        check_size("robot.spheres", robot.spheres, "spheres", allow_large)  # type: ignore[union-attr]
    check_size("steps", len(scene.steps), "steps", allow_large)  # type: ignore[attr-defined]
    check_size("--targets", targets, "targets", allow_large)
