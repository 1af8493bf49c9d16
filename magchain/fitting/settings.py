"""The ``[fit]`` table of a scene: where the measured shapes are and what to estimate.

Only validation of the table's own structure is here (no solver, no CasADi), so the scene parser
can check a fit scene like any other; which values a parameter starts from and how it enters the
model are in :mod:`magchain.fit.parameters`.

The parameters that can be estimated (:data:`PARAMETERS`), each a scene value or a correction of
one, within ``lower <= value <= upper``:

==============================  =====  ======  ==================================================
key                             size   unit    meaning
==============================  =====  ======  ==================================================
``robot.sphere_remanence``      1      T       remanence of every sphere (or ``sphere_moment``)
``robot.sphere_moment``         1      A m²    moment of every sphere
``robot.sphere_mass``           1      kg      mass of every sphere
``robot.skin_youngs_modulus``   1      Pa      Young's modulus of the skin
``robot.skin_thickness``        1      m       wall thickness of the skin
``magnet.remanence``            1      T       remanence of the external magnet (or ``moment``)
``magnet.moment``               1      A m²    moment of the external magnet
``magnet.offset``               3      m       translation added to the magnet's every position
``field.strength``              1      T       the uniform field of every step, scaled by
                                               value / the scene's ``[field] strength``
``gravity.acceleration``        3      m/s²    gravity of every step
``base.position``               3      m       centre of the clamped first sphere
``base.rotation``               3      rad     rotation vector (axis × angle, |angle| <= 0.5 rad)
                                               turning the scene's base direction about the
                                               base centre; its component along the base
                                               direction moves nothing: hold it (bounds 0, 0)
==============================  =====  ======  ==================================================

A component whose ``lower`` equals its ``upper`` is held at that value, not estimated.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..errors import InputError
from ..validate import finite, string

__all__ = ["PARAMETERS", "FitSettings", "ParameterBounds", "parse_fit"]

PARAMETERS: dict[str, int] = {
    "robot.sphere_remanence": 1,
    "robot.sphere_moment": 1,
    "robot.sphere_mass": 1,
    "robot.skin_youngs_modulus": 1,
    "robot.skin_thickness": 1,
    "magnet.remanence": 1,
    "magnet.moment": 1,
    "magnet.offset": 3,
    "field.strength": 1,
    "gravity.acceleration": 3,
    "base.position": 3,
    "base.rotation": 3,
}
"""Estimable parameter -> number of components (module doc)."""

NOT_ESTIMABLE: dict[str, str] = {
    "robot.design": "is not a number",
    "robot.spheres": "is an integer, not a continuous value",
    "robot.sphere_diameter": "sets the model's length scale and contact geometry; it is not "
    "estimated",
    "magnet.position": "differs per step; estimate magnet.offset (added to every position)",
    "magnet.direction": "is a unit vector per step; not estimated",
    "magnet.diameter": "enters the dipole model only through the moment; estimate "
    "magnet.remanence or magnet.moment",
    "magnet.length": "enters the dipole model only through the moment; estimate "
    "magnet.remanence or magnet.moment",
    "field.direction": "is a unit vector per step; not estimated",
    "base.direction": "is a unit vector; estimate base.rotation",
}
"""Scene values that exist but are not fit parameters, and why."""

MAX_ROTATION = 0.5
"""Largest |component| of ``base.rotation`` bounds in rad (a small rotation)."""


@dataclass(frozen=True)
class ParameterBounds:
    """Bounds of one parameter, one value per component (SI, the parameter's unit)."""

    lower: tuple[float, ...]
    upper: tuple[float, ...]


@dataclass(frozen=True)
class FitSettings:
    """The ``[fit]`` table.

    Attributes
    ----------
    measured : str or None
        CSV file of the measured centrelines as written in the scene (relative to the scene's
        folder), or None.
    parameters : dict of str to ParameterBounds
        What to estimate, in the order given.
    """

    measured: str | None = None
    parameters: Mapping[str, ParameterBounds] | None = None


def _components(key: str, value: Any, size: int) -> tuple[float, ...]:
    if size == 1:
        if isinstance(value, list | tuple):
            raise InputError(key, f"must be a number; instead received {value!r}")
        return (finite(key, value),)
    if not isinstance(value, list | tuple) or len(value) != size:
        raise InputError(key, f"must be a list of {size} numbers; instead received {value!r}")
    return tuple(finite(f"{key}[{i}]", v) for i, v in enumerate(value))


def _bounds(name: str, table: Any) -> ParameterBounds:
    if name not in PARAMETERS:
        if name in NOT_ESTIMABLE:
            raise InputError(name, f"cannot be estimated: it {NOT_ESTIMABLE[name]}")
        raise InputError(name, f"unknown parameter (estimable: {', '.join(PARAMETERS)})")
    if not isinstance(table, Mapping):
        raise InputError(name, f"must be a table {{lower = ..., upper = ...}}; got {table!r}")
    for k in table:
        if k not in ("lower", "upper"):
            raise InputError(f"{name}.{k}", "unknown key (allowed: lower, upper)")
    for k in ("lower", "upper"):
        if k not in table:
            raise InputError(f"{name}.{k}", "missing")
    size = PARAMETERS[name]
    lo = _components(f"{name}.lower", table["lower"], size)
    hi = _components(f"{name}.upper", table["upper"], size)
    for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
        if a > b:
            sub = f"[{i}]" if size > 1 else ""
            raise InputError(f"{name}.lower{sub}", f"must be <= upper ({b!r}); instead {a!r}")
    if name == "base.rotation" and any(abs(v) > MAX_ROTATION for v in lo + hi):
        raise InputError(name, f"bounds must lie within ±{MAX_ROTATION} rad (a small rotation)")
    if any(math.isinf(v) for v in lo + hi):  # finite() already refuses; kept for clarity
        raise InputError(name, "bounds must be finite")
    return ParameterBounds(lo, hi)


def parse_fit(table: Mapping[str, Any]) -> FitSettings:
    """A :class:`FitSettings` from the ``[fit]`` table; raises InputError naming the key."""
    for k in table:
        if k not in ("measured", "parameters"):
            raise InputError(k, "unknown key (allowed: measured, parameters)")
    measured = string("measured", table["measured"]) if "measured" in table else None
    params = table.get("parameters", {})
    if not isinstance(params, Mapping):
        raise InputError("parameters", "must be a table of parameter = {lower, upper}")
    out: dict[str, ParameterBounds] = {}
    for name, spec in params.items():
        try:
            out[name] = _bounds(name, spec)
        except InputError as err:
            raise err.within("parameters") from None
    return FitSettings(measured, out)
