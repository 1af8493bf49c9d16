"""``fidelity = "auto"`` and the error estimate of every rung: the estimate holds against the
exact-field, all-pairs reference, auto meets its tolerance, the JSON records the choice, and the
dipole model warns out of its range."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from magchain.cli import main
from magchain.errors import InputError
from magchain.fidelity import (
    SAFETY,
    candidate_rungs,
    estimate_rungs,
    planar_scene,
    solve_with_fidelity,
)
from magchain.models.ball_chain import ChainRung
from magchain.robots import BallChain
from magchain.scene import Base, Environment, Gravity, Magnet, ModelSettings, Scene, UniformField
from magchain.scene_io import load_scene
from magchain.solve.ladder import rung_solver
from magchain.solve.scene_solve import scene_json, solve_scene

D_MAG, L_MAG = 76.2e-3, 38.1e-3


def _err(a, b) -> float:
    return float(np.max(np.linalg.norm(a.positions - b.positions, axis=1)))


@pytest.fixture(scope="module")
def validation(problems_dir):
    scene = load_scene(problems_dir / "validation_down.toml")
    return replace(scene, steps=scene.steps[:2])


@pytest.fixture(scope="module")
def reference(validation):
    """The validation steps by the reference: exact field, all pairs, tight re-sampling."""
    scene = replace(validation, model=ModelSettings("exact"))
    from magchain.fidelity import _params, _run  # the same continuation as solve_scene

    solver = rung_solver(scene.robot, "exact", "ipopt", (D_MAG, L_MAG), resample_tol=1e-11)
    return _run(solver, _params(scene), None)


@pytest.mark.parametrize(
    "rung", ["full", "k2", "k4", "k8", "gradient", "uniform", "noskin", "nogravity", "planar-k3"]
)
def test_estimate_holds_for_each_rung(validation, reference, rung):
    """Linear response: the estimate is the first-order error; where the error is small (below
    a tenth of a diameter) it is within 25 % of the actual one, never far below it."""
    robot = validation.robot
    solver = rung_solver(robot, rung, "ipopt", (D_MAG, L_MAG))
    from magchain.fidelity import _params, _run

    params = _params(validation)
    steps = _run(solver, params, None)
    spec = ChainRung.parse(rung)
    for eq, ref, p in zip(steps, reference, params, strict=True):
        est = estimate_rungs(robot, solver, eq, p, [spec], (D_MAG, L_MAG))[spec.name]
        actual = _err(eq, ref)
        assert actual > 1e-6  # every one of these rungs leaves something out
        if actual < 0.1 * robot.sphere_diameter:
            assert actual <= 1.25 * est
            assert est <= 1.5 * actual


def test_reference_rungs_estimate_zero_and_candidates_sorted(validation):
    robot = validation.robot
    solver = rung_solver(robot, "planar-exact", "ipopt", (D_MAG, L_MAG))
    from magchain.fidelity import _params, rung_cost

    p0 = _params(validation)[0]
    eq = solver.solve(p0)
    est = estimate_rungs(robot, solver, eq, p0, [ChainRung.parse("exact")], (D_MAG, L_MAG))
    assert est["exact"] == 0.0
    cands = candidate_rungs(validation)
    costs = [rung_cost(robot, r) for r in cands]
    assert costs == sorted(costs)
    assert any(r.planar for r in cands)  # the validation scene is planar


def test_auto_meets_its_tolerance_on_the_validation_scene(validation, reference):
    scene = replace(validation, model=ModelSettings("auto", 1e-5))
    steps, choice = solve_with_fidelity(scene)
    assert choice.requested == "auto"
    assert SAFETY * choice.estimated_error <= 1e-5
    for eq, ref in zip(steps, reference, strict=True):
        assert eq.success and eq.stable
        assert _err(eq, ref) <= 1e-6  # the default path: within 1 µm of the reference
    # the dipole model is off by ~0.15 mm here: auto must not have chosen it
    assert ChainRung.parse(choice.name).field == "exact"


def test_loose_tolerance_picks_a_cheaper_rung_that_still_meets_it(validation, reference):
    tol = 2e-3
    scene = replace(validation, model=ModelSettings("auto", tol))
    steps, choice = solve_with_fidelity(scene)
    assert choice.name not in ("exact", "planar-exact")
    for eq, ref in zip(steps, reference, strict=True):
        assert _err(eq, ref) <= tol


def test_explicit_rung_records_name_estimate_and_dipole_warnings(validation):
    result = solve_scene(replace(validation, model=ModelSettings("full")))
    out = scene_json(result)
    model = out["model"]
    assert model["name"] == "full" and model["requested"] == "full"
    # the dipole model's error for this scene: tens of µm, estimated
    assert 1e-5 < model["estimated_error"] < 1e-3
    assert 0.015 < model["dipole_error"] < 0.03
    json.dumps(out, allow_nan=False)


def _near_magnet_scene(fidelity: str) -> Scene:
    robot = BallChain.from_remanence(
        10, 3.175e-3, 1.32, sphere_mass=0.13e-3, skin_youngs_modulus=42.7e3, skin_thickness=0.5e-3
    )
    mag = Magnet.from_remanence(D_MAG, L_MAG, 1.48, (0.03, 0.0, -0.07), (-1.0, 0.0, 0.0))
    env = Environment(magnet=mag, gravity=Gravity())
    return Scene(robot, Base(), (env,), model=ModelSettings(fidelity))


def test_magnet_closer_than_its_diameter_warns_with_the_dipole_model_only():
    full = solve_scene(_near_magnet_scene("full"))
    assert full.model["warnings"] and "magnet diameters" in full.model["warnings"][0]
    assert full.model["dipole_error"] > 0.1
    auto = solve_scene(_near_magnet_scene("auto"))
    assert ChainRung.parse(auto.model["name"]).field == "exact"
    assert auto.model["warnings"] == []
    exact = solve_scene(_near_magnet_scene("exact"))
    actual = _err(auto.steps[0], exact.steps[0])
    assert actual <= auto.model["tolerance"]
    assert actual <= 1.25 * auto.model["estimated_error"] + 1e-7


def test_uniform_field_scene_auto_uses_symbolic_rungs_only(chain_factory):
    robot = chain_factory(6, skin=True)
    env = Environment(field=UniformField(0.01, (0.0, 0.0, 1.0)))
    scene = Scene(robot, Base(), (env,), model=ModelSettings("auto", 1e-3))
    assert planar_scene(scene)
    cands = candidate_rungs(scene)
    assert {r.field for r in cands} == {"dipole"}  # no magnet: field models coincide
    steps, choice = solve_with_fidelity(scene)
    ref = rung_solver(robot, "full", "ipopt").solve(_p(env))
    assert _err(steps[0], ref) <= 1e-3
    assert math.isfinite(choice.estimated_error)


def _p(env):
    from magchain.models.base import pack_params

    return pack_params(Base(), env)


def test_non_planar_scene_is_not_offered_the_planar_rung(chain_factory):
    robot = chain_factory(4)
    env = Environment(field=UniformField(0.01, (0.0, 1.0, 1.0)), gravity=Gravity())
    robot = replace(robot, sphere_mass=1e-4)
    scene = Scene(robot, Base(), (env,))
    assert not planar_scene(scene)
    # without gravity the field alone is planar: only rungs that drop gravity may be planar
    planar = [r for r in candidate_rungs(scene) if r.planar]
    assert planar and all(not r.gravity for r in planar)
    with pytest.raises(InputError) as err:
        rung_solver(robot, "planar", "ipopt").solve(_p(env))
    assert err.value.key == "model.fidelity"


def test_cli_unknown_fidelity_is_exit_2_naming_file_and_key(tmp_path, problems_dir, capsys):
    text = (problems_dir / "validation_down.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(
        text.replace('fidelity = "auto"', 'fidelity = "fastest"').replace(
            'fidelity = "full"', 'fidelity = "fastest"'
        )
    )
    assert main(["solve", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and "model.fidelity" in err and "Traceback" not in err
