"""Scene files: a good scene parses to the right SI values; every bad one is an error naming the
file and the key."""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from magchain.errors import InputError, SceneError
from magchain.physics.dipole import cylinder_moment, sphere_moment
from magchain.scene_io import load_scene

GOOD: dict[str, Any] = {
    "name": "test-scene",
    "description": "a chain, a field, a magnet and gravity",
    "robot": {
        "design": "ball_chain",
        "spheres": 4,
        "sphere_diameter": 3.175e-3,
        "sphere_remanence": 1.32,
        "sphere_mass": 0.13e-3,
        "skin_youngs_modulus": 42.7e3,
        "skin_thickness": 0.3e-3,
    },
    "base": {"position": [0.0, 0.0, 0.0], "direction": [2.0, 0.0, 0.0]},
    "field": {"strength": 0.01, "direction": [0.0, 0.0, 3.0]},
    "magnet": {
        "diameter": 76.2e-3,
        "length": 38.1e-3,
        "remanence": 1.48,
        "position": [0.35, 0.0, -0.05],
        "direction": [1.0, 0.0, 0.0],
    },
    "gravity": {"acceleration": [0.0, 0.0, -9.81]},
    "steps": [
        {"label": "first", "magnet": {"position": [0.3, 0.0, -0.06]}},
        {"field": {"direction": [0.0, 1.0, 0.0]}},
        {"field": {"strength": 0.02}, "magnet": {"direction": [0.0, 0.0, -1.0]}},
    ],
}


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int | str):
        return repr(v) if isinstance(v, int) else '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(v)


def toml_text(data: dict[str, Any]) -> str:
    """TOML for a scene: scalars first, tables as [table], a list of tables as [[key]]."""
    lines = [f"{k} = {_value(v)}" for k, v in data.items() if not isinstance(v, dict | list)]
    lines += [f"{k} = {_value(v)}" for k, v in data.items() if isinstance(v, list)]
    for key, table in data.items():
        if isinstance(table, dict):
            lines.append(f"[{key}]")
            lines += [f"{k} = {_value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _write(tmp_path: Path, data: dict[str, Any]) -> Path:
    path = tmp_path / "scene.toml"
    path.write_text(toml_text(data))
    return path


def test_the_serializer_round_trips_the_good_scene():
    import tomllib

    assert tomllib.loads(toml_text(GOOD)) == GOOD


def test_good_scene_values(tmp_path):
    scene = load_scene(_write(tmp_path, GOOD))
    robot = scene.robot
    assert scene.name == "test-scene" and robot.design == "ball_chain"
    assert robot.spheres == 4
    assert robot.sphere_moment == pytest.approx(sphere_moment(3.175e-3, 1.32), rel=1e-14)
    assert robot.sphere_mass == pytest.approx(0.13e-3)
    assert scene.base.direction == pytest.approx((1.0, 0.0, 0.0))
    assert len(scene.steps) == 3
    first, second, third = scene.steps
    assert first.label == "first"
    # a step overrides only what it names; the rest is inherited from the previous step
    assert first.magnet.position == pytest.approx((0.3, 0.0, -0.06))
    assert first.magnet.direction == pytest.approx((1.0, 0.0, 0.0))
    assert first.magnet.moment == pytest.approx(cylinder_moment(76.2e-3, 38.1e-3, 1.48))
    np.testing.assert_allclose(first.field_vector, [0.0, 0.0, 0.01])
    np.testing.assert_allclose(second.field_vector, [0.0, 0.01, 0.0])
    assert second.magnet.position == pytest.approx((0.3, 0.0, -0.06))
    np.testing.assert_allclose(third.field_vector, [0.0, 0.02, 0.0])
    assert third.magnet.direction == pytest.approx((0.0, 0.0, -1.0))
    for step in scene.steps:
        np.testing.assert_allclose(step.gravity_vector, [0.0, 0.0, -9.81])


def test_minimal_scene_defaults(tmp_path):
    data = {"robot": {"spheres": 2, "sphere_diameter": 1e-3, "sphere_moment": 1e-3}}
    scene = load_scene(_write(tmp_path, data))
    assert scene.name == "scene"  # the file's stem
    assert scene.base.position == (0.0, 0.0, 0.0) and scene.base.direction == (1.0, 0.0, 0.0)
    assert len(scene.steps) == 1
    env = scene.steps[0]
    assert env.field is None and env.magnet is None and env.gravity is None
    assert scene.robot.sphere_moment == 1e-3 and scene.robot.skin_bending_stiffness == 0.0


def test_magnet_moment_may_be_given_instead_of_remanence(tmp_path):
    data = copy.deepcopy(GOOD)
    del data["magnet"]["remanence"]
    data["magnet"]["moment"] = 150.0
    scene = load_scene(_write(tmp_path, data))
    assert scene.steps[0].magnet.moment == 150.0
    assert scene.steps[0].magnet.remanence is None


# -- every bad value names the file and the key --------------------------------------------


def _set(path: str, value: Any) -> Callable[[dict], None]:
    keys = path.split(".")

    def edit(data: dict) -> None:
        node = data
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        node[keys[-1]] = value

    return edit


def _drop(path: str) -> Callable[[dict], None]:
    keys = path.split(".")

    def edit(data: dict) -> None:
        node = data
        for k in keys[:-1]:
            node = node[int(k)] if isinstance(node, list) else node[k]
        del node[keys[-1]]

    return edit


def _both(*edits: Callable[[dict], None]) -> Callable[[dict], None]:
    def edit(data: dict) -> None:
        for e in edits:
            e(data)

    return edit


BAD = [
    # missing
    ("missing-robot", _drop("robot"), "robot"),
    ("missing-spheres", _drop("robot.spheres"), "robot.spheres"),
    ("missing-diameter", _drop("robot.sphere_diameter"), "robot.sphere_diameter"),
    ("missing-remanence", _drop("robot.sphere_remanence"), "robot.sphere_remanence"),
    ("missing-field-strength", _drop("field.strength"), "field.strength"),
    ("missing-field-direction", _drop("field.direction"), "field.direction"),
    ("missing-magnet-length", _drop("magnet.length"), "magnet.length"),
    ("missing-magnet-remanence", _drop("magnet.remanence"), "magnet.remanence"),
    ("missing-skin-thickness", _drop("robot.skin_thickness"), "robot.skin_thickness"),
    # unknown
    ("unknown-top", _set("colour", "red"), "colour"),
    ("unknown-robot", _set("robot.sphere_colour", "red"), "robot.sphere_colour"),
    ("unknown-base", _set("base.angle", 1.0), "base.angle"),
    ("unknown-field", _set("field.gradient", 1.0), "field.gradient"),
    ("unknown-magnet", _set("magnet.grade", "N52"), "magnet.grade"),
    ("unknown-gravity", _set("gravity.g", 9.81), "gravity.g"),
    ("unknown-design", _set("robot.design", "snake"), "robot.design"),
    ("unknown-plan", _set("plan", {"budget": 3.0}), "plan.budget"),
    ("unknown-model", _set("model", {"rung": "full"}), "model.rung"),
    # wrong type
    ("spheres-string", _set("robot.spheres", "ten"), "robot.spheres"),
    ("spheres-float", _set("robot.spheres", 4.0), "robot.spheres"),
    ("spheres-bool", _set("robot.spheres", True), "robot.spheres"),
    ("diameter-string", _set("robot.sphere_diameter", "3 mm"), "robot.sphere_diameter"),
    ("position-short", _set("base.position", [0.0, 0.0]), "base.position"),
    ("position-scalar", _set("base.position", 0.0), "base.position"),
    ("position-string-item", _set("base.position", [0.0, "x", 0.0]), "base.position[1]"),
    ("field-not-table", _set("field", 0.01), "field"),
    ("robot-not-table", _set("robot", 4), "robot"),
    ("name-not-string", _set("name", 5), "name"),
    ("base-not-table", _set("base", [1.0, 0.0, 0.0]), "base"),
    ("fidelity-not-string", _set("model", {"fidelity": 3}), "model.fidelity"),
    ("label-not-string", _set("steps.0.label", 3), "steps[0].label"),
    # negative or zero
    ("negative-diameter", _set("robot.sphere_diameter", -3e-3), "robot.sphere_diameter"),
    ("zero-diameter", _set("robot.sphere_diameter", 0.0), "robot.sphere_diameter"),
    ("negative-mass", _set("robot.sphere_mass", -1e-4), "robot.sphere_mass"),
    ("negative-remanence", _set("robot.sphere_remanence", -1.32), "robot.sphere_remanence"),
    ("negative-modulus", _set("robot.skin_youngs_modulus", -1.0), "robot.skin_youngs_modulus"),
    ("negative-thickness", _set("robot.skin_thickness", -1e-4), "robot.skin_thickness"),
    ("negative-strength", _set("field.strength", -0.01), "field.strength"),
    ("negative-magnet-length", _set("magnet.length", -0.01), "magnet.length"),
    ("zero-magnet-diameter", _set("magnet.diameter", 0.0), "magnet.diameter"),
    ("negative-plan-tolerance", _set("plan", {"tolerance": -1e-4}), "plan.tolerance"),
    (
        "plan-box-inverted",
        _set("plan", {"position_lower": [0.0, 0.0, 0.1], "position_upper": [1.0, 1.0, 0.0]}),
        "plan.position_lower",
    ),
    # too few spheres
    ("zero-spheres", _set("robot.spheres", 0), "robot.spheres"),
    ("one-sphere", _set("robot.spheres", 1), "robot.spheres"),
    ("negative-spheres", _set("robot.spheres", -3), "robot.spheres"),
    # non-finite (TOML inf and nan)
    ("inf-diameter", _set("robot.sphere_diameter", math.inf), "robot.sphere_diameter"),
    ("nan-strength", _set("field.strength", math.nan), "field.strength"),
    ("nan-position", _set("base.position", [0.0, math.nan, 0.0]), "base.position[1]"),
    ("inf-gravity", _set("gravity.acceleration", [0.0, 0.0, -math.inf]), "gravity.acceleration[2]"),
    ("inf-magnet", _set("magnet.position", [math.inf, 0.0, 0.0]), "magnet.position[0]"),
    ("nan-direction", _set("field.direction", [math.nan, 0.0, 1.0]), "field.direction[0]"),
    # zero direction
    ("zero-base-direction", _set("base.direction", [0.0, 0.0, 0.0]), "base.direction"),
    ("zero-field-direction", _set("field.direction", [0.0, 0.0, 0.0]), "field.direction"),
    ("zero-magnet-direction", _set("magnet.direction", [0.0, 0.0, 0.0]), "magnet.direction"),
    ("tiny-direction", _set("base.direction", [1e-300, 0.0, 0.0]), "base.direction"),
    # both remanence and moment
    ("robot-both", _set("robot.sphere_moment", 0.0176), "robot.sphere_moment"),
    ("magnet-both", _set("magnet.moment", 200.0), "magnet.moment"),
    # bad steps
    ("steps-not-array", _set("steps", {"field": {"strength": 0.1}}), "steps"),
    ("step-not-table", _set("steps", [1.0]), "steps[0]"),
    ("step-unknown-key", _set("steps.1.colour", "red"), "steps[1].colour"),
    ("step-unknown-magnet-key", _set("steps.0.magnet.moment", 5.0), "steps[0].magnet.moment"),
    ("step-negative-strength", _set("steps.2.field.strength", -0.5), "steps[2].field.strength"),
    ("step-zero-direction", _set("steps.1.field.direction", [0, 0, 0]), "steps[1].field.direction"),
    (
        "step-nan-position",
        _set("steps.0.magnet.position", [0.3, math.nan, 0.0]),
        "steps[0].magnet.position[1]",
    ),
    ("step-magnet-not-table", _set("steps.0.magnet", 1.0), "steps[0].magnet"),
    (
        "step-moves-absent-magnet",
        _both(_drop("magnet"), _drop("steps.2.magnet")),
        "steps[0].magnet",
    ),
    (
        "step-field-without-strength",
        _both(_drop("field"), _set("steps.1.field", {"direction": [0.0, 1.0, 0.0]})),
        "steps[1].field.strength",
    ),
]


# what the message says, by the case's first word
_SAYS = {
    "missing": "missing",
    "missing-skin-thickness": "must be > 0 when skin_youngs_modulus is > 0",
    "unknown": "unknown",
    "inf": "must be finite",
    "nan": "must be finite",
    "negative": "must be",
    "zero": "must be",
    "one": "must be >= 2",
    "tiny": "non-zero direction",
    "robot-both": "not both",
    "magnet-both": "not both",
}


@pytest.mark.parametrize(("case", "edit", "key"), BAD, ids=[c[0] for c in BAD])
def test_bad_scene_names_the_file_and_the_key(tmp_path, case, edit, key):
    data = copy.deepcopy(GOOD)
    edit(data)
    path = _write(tmp_path, data)
    with pytest.raises(SceneError) as info:
        load_scene(path)
    err = info.value
    assert isinstance(err, InputError)
    assert err.path == str(path)
    assert err.key == key
    assert str(err).startswith(f"{path}: {key}: ")
    assert err.message and "\n" not in str(err)
    says = _SAYS.get(case) or _SAYS.get(case.split("-")[0])
    if case.endswith("direction") and case.startswith("zero"):
        says = "non-zero direction"
    if says is not None:
        assert says in err.message


def test_unparsable_and_missing_files(tmp_path):
    broken = tmp_path / "broken.toml"
    broken.write_text("[robot\nspheres = 3\n")
    with pytest.raises(SceneError, match="not valid TOML") as info:
        load_scene(broken)
    assert info.value.path == str(broken)
    missing = tmp_path / "nope.toml"
    with pytest.raises(SceneError, match="no such file") as info:
        load_scene(missing)
    assert str(info.value).startswith(str(missing))


def test_literal_toml_inf_and_nan_are_rejected(tmp_path):
    text = toml_text(GOOD).replace("sphere_diameter = 0.003175", "sphere_diameter = +inf")
    assert "+inf" in text
    path = tmp_path / "inf.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match="must be finite") as info:
        load_scene(path)
    assert info.value.key == "robot.sphere_diameter"
    path.write_text(toml_text(GOOD).replace("strength = 0.01", "strength = nan"))
    with pytest.raises(SceneError, match="must be finite") as info:
        load_scene(path)
    assert info.value.key == "field.strength"
