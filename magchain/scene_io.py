"""Scene files (TOML, docs/scenes.md) to validated :class:`magchain.scene.Scene` objects.

Every error names the file and the dotted key: ``problems/x.toml: robot.spheres: must be >= 2;
instead received 0``. Unknown keys are errors, not silently ignored.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

from .designs.registry import DEFAULT_DESIGN, DESIGNS
from .errors import InputError, SceneError
from .lumen.parse import parse_lumen
from .scene import (
    FIT_PARAMETERS,
    Base,
    Environment,
    FitSettings,
    Gravity,
    Magnet,
    ModelSettings,
    ParameterBounds,
    PlanSettings,
    Scene,
    UniformField,
)
from .tables import check_keys
from .validate import finite, string

T = TypeVar("T")

__all__ = ["load_scene", "parse_fit", "parse_scene", "read_toml"]

_TOP = {
    "name",
    "description",
    "robot",
    "base",
    "field",
    "magnet",
    "gravity",
    "steps",
    "plan",
    "model",
    "lumen",
    "fit",
}


def _table(value: Any, key: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(key, f"must be a table; instead received {value!r}")
    return value


def _within(prefix: str, fn: Callable[[], Any]) -> Any:
    try:
        return fn()
    except InputError as err:
        raise err.within(prefix) from None


def _string(table: Mapping[str, Any], key: str, default: str) -> str:
    return string(key, table.get(key, default))


# -- robots ---------------------------------------------------------------------------------
def _robot(t: Mapping[str, Any]) -> Any:
    design = _string(t, "design", DEFAULT_DESIGN)
    if design not in DESIGNS:
        raise InputError(
            "design", f"unknown design {design!r} (known: {', '.join(sorted(DESIGNS))})"
        )
    return DESIGNS[design].parse(t)


# -- loads ----------------------------------------------------------------------------------
def _field(t: Mapping[str, Any], prev: UniformField | None) -> UniformField:
    check_keys(t, {"strength", "direction"}, "")
    strength = t.get("strength", None if prev is None else prev.strength)
    direction = t.get("direction", None if prev is None else prev.direction)
    if strength is None:
        raise InputError("strength", "missing")
    if direction is None:
        raise InputError("direction", "missing")
    return UniformField(strength, direction)


def _magnet(t: Mapping[str, Any]) -> Magnet:
    check_keys(
        t,
        {"diameter", "length", "remanence", "moment", "position", "direction"},
        "",
        ("diameter", "length", "position", "direction"),
    )
    return Magnet(**t)


def _gravity(t: Mapping[str, Any]) -> Gravity:
    check_keys(t, {"acceleration"}, "")
    return Gravity(t["acceleration"]) if "acceleration" in t else Gravity()


def _step(t: Mapping[str, Any], prev: Environment, magnet_table: bool) -> Environment:
    check_keys(t, {"magnet", "field", "gravity", "label", "start"}, "")
    env = replace(prev, label=_string(t, "label", ""), start=_string(t, "start", "previous"))
    if "field" in t:
        ft = _table(t["field"], "field")
        env = replace(env, field=_within("field", lambda: _field(ft, prev.field)))
    if "magnet" in t:
        mt = _table(t["magnet"], "magnet")
        if env.magnet is None or not magnet_table:
            raise InputError(
                "magnet", "a step can move the magnet only when the scene has a [magnet] table"
            )

        def moved() -> Magnet:
            check_keys(mt, {"position", "direction"}, "")
            return env.magnet.moved(mt.get("position"), mt.get("direction"))

        env = replace(env, magnet=_within("magnet", moved))
    if "gravity" in t:
        gt = _table(t["gravity"], "gravity")
        env = replace(env, gravity=_within("gravity", lambda: _gravity(gt)))
    return env


def _plan(t: Mapping[str, Any]) -> PlanSettings:
    check_keys(
        t,
        {
            "target",
            "min_distance",
            "position_lower",
            "position_upper",
            "tolerance",
            "method",
            "regularization",
        },
        "",
    )
    return PlanSettings(**dict(t))


def _model(t: Mapping[str, Any]) -> ModelSettings:
    check_keys(t, {"fidelity", "tolerance"}, "")
    return ModelSettings(**dict(t))


# -- [fit] ---------------------------------------------------------------------------------
FIT_NOT_ESTIMABLE: dict[str, str] = {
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

MAX_BASE_ROTATION = 0.5
"""Largest |component| of ``base.rotation`` bounds in rad (a small rotation)."""


def _fit_components(key: str, value: Any, size: int) -> tuple[float, ...]:
    if size == 1:
        if isinstance(value, list | tuple):
            raise InputError(key, f"must be a number; instead received {value!r}")
        return (finite(key, value),)
    if not isinstance(value, list | tuple) or len(value) != size:
        raise InputError(key, f"must be a list of {size} numbers; instead received {value!r}")
    return tuple(finite(f"{key}[{i}]", v) for i, v in enumerate(value))


def _fit_bounds(name: str, table: Any) -> ParameterBounds:
    if name not in FIT_PARAMETERS:
        if name in FIT_NOT_ESTIMABLE:
            raise InputError(name, f"cannot be estimated: it {FIT_NOT_ESTIMABLE[name]}")
        raise InputError(name, f"unknown parameter (estimable: {', '.join(FIT_PARAMETERS)})")
    if not isinstance(table, Mapping):
        raise InputError(name, f"must be a table {{lower = ..., upper = ...}}; got {table!r}")
    check_keys(table, {"lower", "upper"}, name, ("lower", "upper"))
    size = FIT_PARAMETERS[name]
    lo = _fit_components(f"{name}.lower", table["lower"], size)
    hi = _fit_components(f"{name}.upper", table["upper"], size)
    for i, (a, b) in enumerate(zip(lo, hi, strict=True)):
        if a > b:
            sub = f"[{i}]" if size > 1 else ""
            raise InputError(f"{name}.lower{sub}", f"must be <= upper ({b!r}); instead {a!r}")
    if name == "base.rotation" and any(abs(v) > MAX_BASE_ROTATION for v in lo + hi):
        raise InputError(
            name, f"bounds must lie within ±{MAX_BASE_ROTATION} rad (a small rotation)"
        )
    return ParameterBounds(lo, hi)


def parse_fit(table: Mapping[str, Any]) -> FitSettings:
    """A :class:`FitSettings` from the ``[fit]`` table; raises InputError naming the key."""
    check_keys(table, {"measured", "parameters"}, "")
    measured = string("measured", table["measured"]) if "measured" in table else None
    params = table.get("parameters", {})
    if not isinstance(params, Mapping):
        raise InputError("parameters", "must be a table of parameter = {lower, upper}")
    out: dict[str, ParameterBounds] = {}
    for name, spec in params.items():
        try:
            out[name] = _fit_bounds(name, spec)
        except InputError as err:
            raise err.within("parameters") from None
    return FitSettings(measured, out)


def parse_scene(
    data: Mapping[str, Any], default_name: str = "scene", base_dir: Path | None = None
) -> Scene:
    """A :class:`Scene` from a parsed TOML mapping; raises :class:`InputError` naming the key
    (``base_dir``: where files the scene names, e.g. a lumen branch's CSV, are looked for)."""
    if "workspace" in data or "designs" in data:
        raise InputError(
            "workspace", "this is a workspace file, not a scene: run `magchain workspace` on it"
        )
    if "insertion" in data:
        raise InputError("insertion", "this is a navigation scene: run `magchain navigate` on it")
    check_keys(data, _TOP, "", ("robot",))
    name = _string(data, "name", default_name)
    description = _string(data, "description", "")
    robot = _within("robot", lambda: _robot(_table(data["robot"], "")))
    base = _within("base", lambda: _base(data))
    first = Environment(
        field=_within("field", lambda: _field(_table(data["field"], ""), None))
        if "field" in data
        else None,
        magnet=_within("magnet", lambda: _magnet(_table(data["magnet"], "")))
        if "magnet" in data
        else None,
        gravity=_within("gravity", lambda: _gravity(_table(data["gravity"], "")))
        if "gravity" in data
        else None,
    )
    steps_data = data.get("steps", [])
    if not isinstance(steps_data, list):
        raise InputError("steps", "must be an array of tables ([[steps]])")
    steps: list[Environment] = []
    prev = first
    for i, st in enumerate(steps_data):
        prev = _within(
            f"steps[{i}]", lambda st=st, prev=prev: _step(_table(st, ""), prev, "magnet" in data)
        )
        steps.append(prev)
    plan = (
        _within("plan", lambda: _plan(_table(data["plan"], "")))
        if "plan" in data
        else PlanSettings()
    )
    model = (
        _within("model", lambda: _model(_table(data["model"], "")))
        if "model" in data
        else ModelSettings()
    )
    lumen = (
        _within("lumen", lambda: parse_lumen(_table(data["lumen"], ""), base_dir))
        if "lumen" in data
        else None
    )
    fit = _within("fit", lambda: parse_fit(_table(data["fit"], ""))) if "fit" in data else None
    return Scene(
        robot=robot,
        base=base,
        steps=tuple(steps) or (first,),
        name=name,
        description=description,
        plan=plan,
        model=model,
        lumen=lumen,
        fit=fit,
    )


def _base(data: Mapping[str, Any]) -> Base:
    if "base" not in data:
        return Base()
    t = _table(data["base"], "")
    check_keys(t, {"position", "direction"}, "")
    return Base(**dict(t))


def read_toml(path: str | Path, parse: Callable[[dict[str, Any], str], T]) -> T:
    """Read the TOML file ``path`` and ``parse(data, stem)`` it; every problem (missing,
    unreadable, not TOML, a bad value) is a :class:`SceneError` naming the file and the key."""
    path = Path(path)
    try:
        with path.open("rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise SceneError(str(path), "", "no such file") from None
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(path), "", f"not valid TOML ({err})") from None
    except UnicodeDecodeError as err:
        raise SceneError(
            str(path),
            "",
            f"not UTF-8 text (byte {err.object[err.start]:#04x} at offset "
            f"{err.start}); save the file as UTF-8",
        ) from None
    except OSError as err:
        raise SceneError(str(path), "", f"cannot be read ({err.strerror})") from None
    try:
        return parse(data, path.stem)
    except InputError as err:
        raise err.in_file(str(path)) from None


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene file; raises :class:`SceneError` naming the file and the key.

    A relative ``[fit] measured`` path (and a lumen branch's CSV) is taken relative to the scene
    file's folder."""
    base_dir = Path(path).parent
    scene = read_toml(path, lambda data, stem: parse_scene(data, stem, base_dir))
    if scene.fit is not None and scene.fit.measured is not None:
        where = base_dir / scene.fit.measured
        scene = replace(scene, fit=replace(scene.fit, measured=str(where)))
    return scene
