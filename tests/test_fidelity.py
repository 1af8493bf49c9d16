"""``fidelity = "auto"`` and the error estimate of every rung: the estimate holds against the
exact-field, all-pairs reference, auto meets its tolerance, the JSON records the choice, and the
dipole model warns out of its range."""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import replace

import numpy as np
import pytest

from magchain.cli import main
from magchain.errors import InputError
from magchain.models.ball_chain import ChainRung
from magchain.robots import BallChain
from magchain.scene import Base, Environment, Gravity, Magnet, ModelSettings, Scene, UniformField
from magchain.scene_io import load_scene
from magchain.scenes.fidelity import (
    SAFETY,
    candidate_rungs,
    estimate_rungs,
    planar_scene,
    solve_with_fidelity,
)
from magchain.scenes.ladder import rung_solver
from magchain.scenes.solve import scene_json, solve_scene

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
    from magchain.scenes.fidelity import scene_params as _params
    from magchain.scenes.fidelity import solve_steps as _run  # the same continuation as solve_scene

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
    from magchain.scenes.fidelity import scene_params as _params
    from magchain.scenes.fidelity import solve_steps as _run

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
    from magchain.scenes.fidelity import rung_cost
    from magchain.scenes.fidelity import scene_params as _params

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


# -- the estimate's physics: linear response, saddles, truncation -----------------------------
def _field_env(strength: float = 0.01, angle_deg: float = 90.0, gravity: bool = False):
    a = math.radians(angle_deg)
    return Environment(
        field=UniformField(strength, (math.cos(a), 0.0, math.sin(a))),
        gravity=Gravity() if gravity else None,
    )


def test_estimate_is_infinite_at_a_saddle(chain_factory):
    """The straight chain in an exactly anti-parallel field is stationary but unstable: no
    first-order distance to a minimum exists, and the estimate says so."""
    robot = chain_factory(5, skin=True)
    p = _p(_field_env(0.01, 180.0))
    solver = rung_solver(robot, "full", "ipopt")
    eq = solver.solve(p, escape=False)
    assert eq.success and not eq.stable
    est = estimate_rungs(robot, solver, eq, p, [ChainRung.parse("k1")])
    assert est["k1"] == math.inf


def test_neighbour_estimates_shrink_with_n_and_are_first_order(chain_factory):
    """One equilibrium of the reference gives every kN's estimate: they shrink as N grows,
    vanish at N = n − 1 (all pairs) and equal the planar rung's on a planar scene. Estimated at
    each rung's own equilibrium (as ``auto`` checks its choice), the estimate's relative error
    falls with the error itself, as a first-order estimate's must."""
    robot = chain_factory(6, skin=True)
    p = _p(_field_env(0.01, 90.0))
    ref_solver = rung_solver(robot, "full", "ipopt")
    ref = ref_solver.solve(p)
    rungs = [ChainRung.parse(f"k{k}") for k in range(1, 6)]
    rungs += [ChainRung.parse(f"planar-k{k}") for k in range(1, 5)]
    est = estimate_rungs(robot, ref_solver, ref, p, rungs)
    ks = [est[f"k{k}"] for k in range(1, 6)]
    assert all(a > b for a, b in itertools.pairwise(ks))
    assert ks[-1] == 0.0  # k5 of 6 spheres is all pairs
    misses = []
    for k in range(1, 5):
        assert est[f"planar-k{k}"] == pytest.approx(est[f"k{k}"], rel=1e-9)
        solver = rung_solver(robot, f"k{k}", "ipopt")
        eq = solver.solve(p)
        own = estimate_rungs(robot, solver, eq, p, [rungs[k - 1]])[f"k{k}"]
        actual = _err(eq, ref)
        misses.append(abs(own - actual) / actual)
    assert all(a > b for a, b in itertools.pairwise(misses))
    assert misses[0] < 0.3  # k1: 0.2 d off, the linear response still within 30 %
    assert misses[-1] < 0.05  # k4: 0.025 d off, within 5 %


def test_estimate_of_a_dropped_load_is_first_order_in_it(chain_factory):
    """Dropping gravity: the estimate and the actual error both double when the sphere mass
    doubles (small loads: linear response), and agree with each other."""
    env = _field_env(0.01, 90.0, gravity=True)
    p = _p(env)
    ests, actuals = [], []
    for mass in (2e-6, 4e-6):
        robot = chain_factory(5, skin=True, mass=mass)
        solver = rung_solver(robot, "full", "ipopt")
        ref = solver.solve(p)
        ests.append(
            estimate_rungs(robot, solver, ref, p, [ChainRung.parse("nogravity")])["nogravity"]
        )
        actuals.append(_err(rung_solver(robot, "nogravity", "ipopt").solve(p), ref))
    assert ests[0] > 1e-6  # a few µm: measurable, far below a diameter
    assert ests[1] / ests[0] == pytest.approx(2.0, rel=0.01)
    assert actuals[1] / actuals[0] == pytest.approx(2.0, rel=0.01)
    for e, a in zip(ests, actuals, strict=True):
        assert a == pytest.approx(e, rel=0.01)


def test_auto_with_an_unreachable_tolerance_solves_the_reference_model(chain_factory):
    """No truncation meets 1 pm: auto keeps all pairs, the skin and the field model, and its
    shape is the reference's."""
    robot = chain_factory(5, skin=True)
    env = _field_env(0.01, 90.0)
    scene = Scene(robot, Base(), (env,), model=ModelSettings("auto", 1e-12))
    steps, choice = solve_with_fidelity(scene)
    spec = ChainRung.parse(choice.name)
    assert spec.neighbours is None and spec.skin and spec.gravity
    ref = rung_solver(robot, "full", "ipopt").solve(_p(env))
    assert _err(steps[0], ref) < 1e-9
    assert choice.estimated_error == 0.0


def test_long_chains_start_from_their_k8_twin(monkeypatch):
    """``ladder_start``: a chain longer than the all-pairs limit, at a rung with more than 8
    neighbours, gets its k8 twin's equilibrium; the all-pairs solve from it converges to the
    same equilibrium as the cold solve from straight (where that one converges), in fewer
    iterations. Shorter chains and rungs with <= 8 neighbours get no start."""
    import magchain.scenes.fidelity as fidelity
    from magchain.models.base import pack_params

    robot = BallChain.from_remanence(12, 1e-3, 1.3)
    p = pack_params(Base(), Environment(field=UniformField(0.03, (0.0, 1.0, 0.0))))
    assert fidelity.ladder_start(robot, "full", p) is None  # 12 <= 30 spheres
    monkeypatch.setattr(fidelity, "PILOT_ALL_PAIRS_MAX", 10)
    assert fidelity.ladder_start(robot, "k4", p) is None
    near = fidelity.ladder_start(robot, "full", p)
    assert near is not None and near.success and near.model.startswith("k8")
    full = rung_solver(robot, "full")
    cold = full.solve(p)
    warm = full.solve(p, near.x, None)
    assert cold.success and warm.success and warm.stable
    assert _err(warm, cold) < 1e-9
    assert warm.iterations < cold.iterations
    # the k8 twin is within its own error estimate of the answer
    assert 0.0 < _err(near, cold) < 1e-4
