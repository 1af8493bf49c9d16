"""Navigation scene files (TOML) to validated navigation scenes.

A navigation scene is a scene (:mod:`magchain.scene_io`) with a ``[lumen]`` and the tables
``[insertion]`` (required), ``[tube]`` (optional) and ``[steer]`` (required). It has no
``[base]``: the robot enters tip first at the entrance branch's first point, along its first
segment. Explicit loads are ``[[steps]]`` tables that each give ``inserted`` (m): from that
inserted length on, that step's field/magnet apply (``[steer] policy = "fixed"``, the default
when the scene has ``[[steps]]``). Every error names the file and the dotted key.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..scene_io import parse_scene, read_toml
from ..tables import check_keys
from ..validate import finite
from .settings import InsertionSettings, NavigationScene, SteerSettings, Tube

__all__ = ["NAVIGATION_TABLES", "is_navigation", "load_navigation", "parse_navigation"]

NAVIGATION_TABLES = ("insertion", "tube", "steer")
"""Top-level tables a navigation scene adds to a scene."""

_KEYS = {
    "insertion": ({"start", "stop", "step", "stop_when_entered"}, ("stop", "step")),
    "tube": ({"outer_diameter", "inner_diameter", "youngs_modulus", "segment_length"}, ()),
    "steer": (
        {"target", "policy", "strength", "lead", "turn", "depth", "magnet_side"},
        ("target",),
    ),
}


def is_navigation(data: Mapping[str, Any]) -> bool:
    """Whether parsed TOML ``data`` is a navigation scene (it has an ``[insertion]``)."""
    return "insertion" in data


def _table(data: Mapping[str, Any], key: str) -> Mapping[str, Any]:
    t = data[key]
    if not isinstance(t, Mapping):
        raise InputError("", f"must be a table; instead received {t!r}")
    allowed, required = _KEYS[key]
    check_keys(t, allowed, "", required)
    return t


def _within(prefix: str, fn: Any) -> Any:
    try:
        return fn()
    except InputError as err:
        raise err.within(prefix) from None


def _robot_radius(robot: Any) -> float:
    """Half the robot's diameter, m (sphere or rod)."""
    d = getattr(robot, "sphere_diameter", None)  # a ball chain's spheres, else a rod's diameter
    return 0.5 * (d if d is not None else robot.outer_diameter)


def parse_navigation(
    data: Mapping[str, Any], default_name: str = "scene", base_dir: Path | None = None
) -> NavigationScene:
    """A :class:`NavigationScene` from a parsed TOML mapping; InputError names the key."""
    if "insertion" not in data:
        raise InputError("insertion", "missing: `magchain navigate` needs an [insertion] table")
    if "steer" not in data:
        raise InputError("steer", "missing: give at least [steer] target = the branch to enter")
    if "base" in data:
        raise InputError(
            "base",
            "a scene with [insertion] has no [base]: the robot enters at the lumen's entrance",
        )
    if "lumen" not in data:
        raise InputError("lumen", "missing: `magchain navigate` needs a [lumen]")
    insertion = _within("insertion", lambda: InsertionSettings(**_table(data, "insertion")))
    tube = _within("tube", lambda: Tube(**_table(data, "tube"))) if "tube" in data else None
    steer_t = dict(_within("steer", lambda: _table(data, "steer")))
    if "policy" not in steer_t:
        steer_t["policy"] = "fixed" if data.get("steps") else "path"
    steer = _within("steer", lambda: SteerSettings(**steer_t))

    # the steps' insertion schedule; the rest of each [[steps]] table is an ordinary step
    rest = {k: v for k, v in data.items() if k not in NAVIGATION_TABLES}
    steps = data.get("steps", [])
    at: list[float] = []
    if isinstance(steps, list) and steps:
        if steer.policy != "fixed":
            raise InputError(
                "steer.policy",
                f"{steer.policy!r} chooses the loads itself; per-step loads ([[steps]]) need "
                '"fixed"',
            )
        plain = []
        for i, st in enumerate(steps):
            if not isinstance(st, Mapping):
                raise InputError(f"steps[{i}]", "must be a table")
            if "inserted" not in st:
                raise InputError(
                    f"steps[{i}].inserted",
                    "missing: a navigation step gives the inserted length (m) it applies from",
                )
            v = _within(f"steps[{i}]", lambda st=st: finite("inserted", st["inserted"]))
            if at and v <= at[-1]:
                raise InputError(f"steps[{i}].inserted", "must increase from step to step")
            at.append(v)
            plain.append({k: w for k, w in st.items() if k != "inserted"})
        rest["steps"] = plain

    # the base is the entrance: parse the lumen first to know where it is
    from ..lumen.parse import parse_lumen

    lumen = _within("lumen", lambda: parse_lumen(data["lumen"], base_dir))
    rest["base"] = {
        "position": [float(v) for v in lumen.entrance_point],
        "direction": [float(v) for v in lumen.entrance_direction],
    }
    scene = parse_scene(rest, default_name=default_name, base_dir=base_dir)
    robot = scene.robot
    _within("lumen", lambda: lumen.check_robot(_robot_radius(robot), key="lumen"))
    if tube is not None:
        try:
            lumen.check_robot(tube.radius)
        except InputError as err:
            raise InputError("tube.outer_diameter", err.message) from None

    from .steering import branch_path

    branch_path({b.name: b.points for b in lumen.branches}, lumen.entrance, steer.target)
    first = scene.steps[0]
    if steer.policy == "path":
        if first.field is not None and first.magnet is not None:
            raise InputError(
                "steer.policy",
                '"path" turns either the [field] or the [magnet]; the scene has both',
            )
        if first.field is None and first.magnet is None:
            raise InputError("steer.policy", '"path" needs a [field] or a [magnet] to turn')
        source = "magnet" if first.magnet is not None else "field"
    else:
        source = "none"
    schedule = tuple(zip(at, scene.steps, strict=True)) if at else ()
    if schedule:  # the loads before the first explicit step are the scene's own tables
        from dataclasses import replace

        first_env = replace(scene.steps[0], field=None, magnet=None)
        scene = replace(scene, steps=(_top_environment(scene, data, first_env),))
    return NavigationScene(scene, insertion, tube, steer, schedule, source)


def _top_environment(scene: Any, data: Mapping[str, Any], fallback: Any) -> Any:
    """The environment of the scene's top-level tables alone (before any [[steps]])."""
    plain = {k: v for k, v in data.items() if k not in (*NAVIGATION_TABLES, "steps", "lumen")}
    plain["robot"] = data["robot"]
    return parse_scene(plain).steps[0] if plain else fallback


def load_navigation(path: str | Path) -> NavigationScene:
    """Read and validate a navigation scene file; SceneError names the file and the key."""
    path = Path(path)
    return read_toml(
        path, lambda data, stem: parse_navigation(data, default_name=stem, base_dir=path.parent)
    )
