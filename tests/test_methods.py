"""The method ladder: every method solves the same statics, reports the same verdicts, and the fast
paths (Newton steps, compiled code, the reach box) change nothing but the time."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from chain_reference import PlanarChain

from magchain.bench.loads import validation_path
from magchain.errors import InputError
from magchain.models.base import pack_params
from magchain.models.factory import build_model
from magchain.robots import BallChain
from magchain.scene import Base, Environment, Gravity, UniformField
from magchain.scenes.solvers import solver_for
from magchain.solve import codegen
from magchain.solve.continuation import continue_to, solve_path
from magchain.solve.forward import ForwardSolver, SolverOptions, reach_box
from magchain.solve.methods import DEFAULT_METHOD, METHODS, check_method, make_method
from magchain.solve.newton import DESCENT_STATUS, NEWTON_STATUS
from magchain.solve.stability import reduced_hessian

VALIDATION = Path(__file__).resolve().parents[1] / "problems" / "validation_down.toml"
"""The shipped validation scene (robot, base, magnet of the load paths)."""

D, BR = 3.175e-3, 1.32

# Honest agreement with IPOPT at tol 1e-12, in m: IPOPT, SQP and Newton stop on the KKT residual
# at 1e-10 (scaled), L-BFGS at IPOPT's acceptable level, scipy's on changes of f
TOLERANCE_M = {
    "ipopt": 1e-9,
    "newton": 1e-9,
    "sqp": 1e-9,
    "ipopt-codegen": 1e-9,
    "newton-codegen": 1e-9,
    "ipopt-lbfgs": 1e-7,
    "scipy-slsqp": 1e-7,
    "scipy-trust-constr": 1e-7,
}


def _params(strength: float, angle_deg: float, gravity: bool = True) -> np.ndarray:
    """A uniform field at ``angle_deg`` from +x toward -z, and gravity along -z."""
    a = math.radians(angle_deg)
    env = Environment(
        field=UniformField(strength, (math.cos(a), 0.0, -math.sin(a))),
        gravity=Gravity((0.0, 0.0, -9.81 if gravity else 0.0)),
    )
    return pack_params(Base(), env)


def _xy_field(strength: float, angle_deg: float) -> np.ndarray:
    a = math.radians(angle_deg)
    field = UniformField(strength, (math.cos(a), math.sin(a), 0.0))
    return pack_params(Base(), Environment(field=field))


@pytest.fixture(scope="module", autouse=True)
def _private_cache(tmp_path_factory):
    """Compiled code goes to a cache of this test module, not the user's."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path_factory.mktemp("codegen")))
        yield


@pytest.fixture(scope="module")
def chain4():
    """Four validation spheres with skin and weight, and their model."""
    robot = BallChain.from_remanence(
        4, D, BR, sphere_mass=0.13e-3, skin_youngs_modulus=42.7e3, skin_thickness=0.5e-3
    )
    return robot, build_model(robot)


@pytest.fixture(scope="module")
def reference4(chain4):
    """IPOPT at tol 1e-12: the cold solution at 60° and a continuation step 60° → 61°."""
    _, model = chain4
    ref = ForwardSolver(model, SolverOptions(tol=1e-12))
    cold = ref.solve(_params(0.02, 60.0))
    step = ref.solve(_params(0.02, 61.0), cold.x, cold.lam_g)
    assert cold.success and cold.stable and step.success and step.stable
    return cold, step


@pytest.fixture(scope="module")
def methods4(chain4):
    _, model = chain4
    return {name: make_method(name, model) for name in METHODS}


# -- the registry -------------------------------------------------------------------------------


def test_registry_names_every_method_and_the_default(methods4):
    assert DEFAULT_METHOD == "newton"
    assert [solver.name for solver in methods4.values()] == list(METHODS)


def test_method_reference_is_the_first_principles_minimum(reference4):
    """The IPOPT solution every method is compared with, against the planar energy written in
    tests/chain_reference.py (field and gravity in the x-z plane: the chain stays in it)."""
    cold, _ = reference4
    a = math.radians(60.0)
    ref = PlanarChain(4, D, BR, mass=0.13e-3, E=42.7e3, t=0.5e-3, g=(0.0, 0.0, -9.81),
                      B=(0.02 * math.cos(a), 0.0, -0.02 * math.sin(a)))  # fmt: skip
    best = ref.minimize([np.zeros(6), np.full(6, 0.3)])
    p, u = ref.shape(best.x)
    np.testing.assert_allclose(cold.positions, p, atol=1e-8)
    np.testing.assert_allclose(cold.dipoles, u, atol=1e-6)
    assert cold.energy["total"] == pytest.approx(best.fun * ref.e0, rel=1e-9)


@pytest.mark.parametrize("bad", ["ipopt2", "", "IPOPT", None, 3])
def test_unknown_method_is_an_input_error(chain4, bad):
    robot, model = chain4
    with pytest.raises(InputError) as err:
        make_method(bad, model)
    assert err.value.key == "method" and "ipopt" in err.value.message
    with pytest.raises(InputError):
        check_method(bad)
    with pytest.raises(InputError):
        solver_for(robot, method=bad)


# -- every method solves the same statics ---------------------------------------------------------


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_finds_the_reference_cold_and_warm(methods4, reference4, name):
    cold_ref, step_ref = reference4
    solver = methods4[name]
    tol = TOLERANCE_M[name]
    cold = solver.solve(_params(0.02, 60.0))
    assert cold.success and cold.stable and cold.method == name
    np.testing.assert_allclose(cold.positions, cold_ref.positions, atol=tol)
    np.testing.assert_allclose(cold.dipoles, cold_ref.dipoles, atol=tol / D)
    assert cold.energy["total"] == pytest.approx(cold_ref.energy["total"], rel=1e-6)
    assert cold.min_eigenvalue == pytest.approx(cold_ref.min_eigenvalue, rel=1e-3)
    # a warm step from the reference solution (its multipliers) to the next load
    step = solver.solve(_params(0.02, 61.0), cold_ref.x, cold_ref.lam_g)
    assert step.success and step.stable
    np.testing.assert_allclose(step.positions, step_ref.positions, atol=tol)
    # the bend is real: the tip went down by more than a diameter
    assert step.tip[2] < -D


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_reports_the_antiparallel_saddle(methods4, name):
    """The straight chain in a field against it is stationary by symmetry and unstable above the
    buckling field: every method stays on it from the straight start and calls it a saddle."""
    solver = methods4[name]
    p = _params(0.05, 180.0, gravity=False)
    saddle = solver.solve(p, escape=False)
    assert saddle.success and not saddle.stable and saddle.min_eigenvalue < -1e-3
    np.testing.assert_allclose(saddle.positions[:, 1:], 0.0, atol=1e-9)
    assert not saddle.escaped_saddle


def test_newton_step_from_the_saddle_reports_it_and_escape_leaves_it(methods4):
    solver = methods4["newton"]
    p = _params(0.05, 180.0, gravity=False)
    saddle = solver.solve(p, escape=False)
    again = solver.solve(p, saddle.x, saddle.lam_g, escape=False)
    assert again.success and not again.stable
    assert again.extra.get("fallback") == "not a minimum"
    out = solver.solve(p, saddle.x, saddle.lam_g)
    assert out.success and out.stable and out.escaped_saddle
    assert out.energy["total"] < saddle.energy["total"]


def test_newton_escape_by_descent_reaches_the_minimum_of_the_ipopt_escape(methods4):
    """The Newton method leaves a saddle by the projected descent, IPOPT by a cold solve from
    the same perturbed points: the same minimum (the field along the axis: any turn about it)."""
    newton, ipopt = methods4["newton"], methods4["ipopt"]
    p = _params(0.05, 180.0, gravity=False)
    saddle = ipopt.solve(p, escape=False)
    by_descent = newton.solve(p, saddle.x, saddle.lam_g)
    by_ipopt = ipopt.solve(p, saddle.x, saddle.lam_g)
    assert by_descent.escaped_saddle and by_ipopt.escaped_saddle
    assert by_descent.status == DESCENT_STATUS and by_ipopt.status != DESCENT_STATUS
    assert by_descent.stable and by_ipopt.stable
    assert by_descent.energy["total"] == pytest.approx(by_ipopt.energy["total"], rel=1e-9)
    assert by_descent.min_eigenvalue == pytest.approx(by_ipopt.min_eigenvalue, rel=1e-6)
    a, b = by_descent.positions, by_ipopt.positions  # the shape, up to a turn about the axis
    np.testing.assert_allclose(a[:, 0], b[:, 0], atol=1e-9)
    radial = [np.linalg.norm(q[:, 1:], axis=1) for q in (a, b)]
    np.testing.assert_allclose(radial[0], radial[1], atol=1e-9)


# -- Newton steps ------------------------------------------------------------------------------


def test_newton_continuation_step_equals_ipopt_and_skips_it(chain4):
    robot, _ = chain4
    newton, ipopt = solver_for(robot, method="newton"), solver_for(robot, method="ipopt")
    angles = np.arange(0.0, 31.0, 1.0)
    by_newton = solve_path(newton, [_params(0.02, a) for a in angles])
    by_ipopt = solve_path(ipopt, [_params(0.02, a) for a in angles])
    assert all(e.success and e.stable and not e.snap for e in by_newton)
    assert all(e.status == NEWTON_STATUS and "fallback" not in e.extra for e in by_newton[1:])
    for a, b in zip(by_newton, by_ipopt, strict=True):
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-9)
        assert a.min_eigenvalue == pytest.approx(b.min_eigenvalue, rel=1e-6)


def test_active_set_tells_contacts_from_interior_point_leftovers():
    """After an interior-point solve every open inequality keeps |λ|·gap ≈ μ: with a large μ
    its multiplier alone exceeds ACTIVE_MULTIPLIER on every row. Active are the rows at their
    bound and those whose multiplier exceeds their gap (gap ≤ √μ), not the open ones."""
    from magchain.solve.stability import active_set

    n_eq, mu = 2, 1e-4
    gap = np.array([0.0, 0.0, 1e-9, 1e-5, 0.05, 0.3, 2.0])  # the first two: equalities
    lam = np.concatenate([[0.7, -0.2], -mu / np.maximum(gap[n_eq:], 1e-12)])
    lam[n_eq] = -0.5  # a contact: at its bound, with a force
    active = active_set(gap, np.zeros(gap.size), lam, n_eq)
    assert active.tolist() == [True, True, True, True, False, False, False]
    # a converged contact with a force and an open row without one
    lam = np.array([0.7, -0.2, -0.5, 0.0, 0.0, 0.0, 0.0])
    gap = np.array([0.0, 0.0, 3e-8, 1e-6, 1e-3, 0.3, 2.0])
    assert active_set(gap, np.zeros(gap.size), lam, n_eq).tolist() == [True] * 3 + [False] * 4


def test_a_newton_step_from_interior_point_leftovers_equals_the_clean_one(chain4):
    """A continuation step from an equilibrium whose open inequalities carry the multipliers
    an interior-point solve leaves (|λ|·gap = 1e-4) is the step from the clean multipliers:
    one Newton solve, the same shape; none of those rows is taken as a contact."""
    robot, model = chain4
    newton = solver_for(robot, method="newton")
    p0, p1 = _params(0.02, 60.0), _params(0.02, 61.0)
    eq = newton.solve(p0)
    _, _, g = newton.kkt_at(eq.x, p0, eq.lam_g)
    gap = (g - model.lbg)[model.n_eq :]
    assert gap.size and gap.min() > 1e-3  # no contact here
    lam = eq.lam_g.copy()
    lam[model.n_eq :] = -1e-4 / gap
    clean = continue_to(newton, p0, eq, p1)
    left = continue_to(newton, p0, replace(eq, lam_g=lam), p1)
    assert clean.status == left.status == NEWTON_STATUS and left.substeps == clean.substeps == 1
    np.testing.assert_allclose(left.positions, clean.positions, atol=1e-12)


def test_a_step_from_a_start_that_did_not_converge_is_one_solve(chain4, reference4):
    """A start that is not an equilibrium (a solve that stopped, its multipliers its
    initial guesses) has no branch to follow: the step is one solve from its shape, which
    finds the reference."""
    robot, _ = chain4
    newton = solver_for(robot, method="newton")
    p0, p1 = _params(0.02, 60.0), _params(0.02, 61.0)
    eq = newton.solve(p0)
    stopped = replace(eq, success=False, status="Maximum_WallTime_Exceeded")
    stopped = replace(stopped, lam_g=np.full(eq.lam_g.shape, -1e9))
    step = continue_to(newton, p0, stopped, p1)
    assert step.success and step.stable and step.substeps == 1
    np.testing.assert_allclose(step.positions, reference4[1].positions, atol=1e-8)


def test_newton_refuses_more_active_rows_than_variables():
    """Fourteen spheres have more constraint rows (every pair) than variables: multipliers
    that make every row active (a solve's initial guesses) are refused at once, not factored
    into a singular KKT matrix of every constraint's size."""
    robot = BallChain.from_remanence(14, D, BR, skin_youngs_modulus=42.7e3, skin_thickness=5e-4)
    newton = solver_for(robot, method="newton")
    model = newton.model
    assert model.lbg.size > model.nx
    p = _params(0.02, 60.0)
    eq = newton.solve(p)
    assert eq.success
    found, reason = newton.newton(p, eq.x, np.full(eq.lam_g.shape, -1e9))
    assert found is None and reason == "more active constraints than variables"
    assert newton.predict(eq.x, np.full(eq.lam_g.shape, -1e9), p, _params(0.02, 61.0)) is None


@pytest.fixture(scope="module")
def catheter_contact():
    """Three bare spheres in 50 mT turned in the xy plane: between 165° and 170° the last
    sphere comes to rest on the catheter behind the base (its inequality becomes active)."""
    robot = BallChain.from_remanence(3, D, BR)
    ipopt = solver_for(robot, method="ipopt")
    path = solve_path(ipopt, [_xy_field(0.05, a) for a in np.arange(90.0, 171.0, 5.0)])
    return robot, ipopt, path[-2], path[-1]


def test_newton_hands_the_step_to_ipopt_when_a_contact_closes(catheter_contact):
    robot, ipopt, before, after = catheter_contact
    g_before = ipopt.evaluate(before.x, _xy_field(0.05, 165.0))["g"]
    g_after = ipopt.evaluate(after.x, _xy_field(0.05, 170.0))["g"]
    assert g_before[-1] > 0.1 and abs(g_after[-1]) < 1e-7  # the catheter row: open, then shut
    assert after.lam_g[-1] < -1e-3  # pressing on the catheter
    newton = solver_for(robot, method="newton")
    found, reason = newton.newton(_xy_field(0.05, 170.0), before.x, before.lam_g)
    assert found is None and reason
    step = newton.solve(_xy_field(0.05, 170.0), before.x, before.lam_g)
    assert step.success and step.stable and step.extra["fallback"] == reason
    assert step.status != NEWTON_STATUS
    np.testing.assert_allclose(step.positions, after.positions, atol=1e-9)


def test_newton_hands_the_step_to_ipopt_when_a_contact_opens():
    """Two bare spheres, the field turned in the xy plane past 180°: sphere 2 is held by the base
    plane (the catheter); turned back to 175° it leaves the plane, which Newton on the old
    active set sees as a contact force that pulls."""
    robot = BallChain.from_remanence(2, D, BR)
    ipopt, newton = solver_for(robot, method="ipopt"), solver_for(robot, method="newton")
    path = solve_path(ipopt, [_xy_field(0.05, a) for a in (90.0, 120.0, 150.0, 170.0, 190.0)])
    held = path[-1]
    assert abs(held.positions[1, 0]) < 1e-9 and held.lam_g[-1] < -0.1  # pressed on the plane
    p = _xy_field(0.05, 175.0)
    found, reason = newton.newton(p, held.x, held.lam_g)
    assert found is None and reason == "active set changed (a contact opens)"
    step = newton.solve(p, held.x, held.lam_g)
    want = ipopt.solve(p, held.x, held.lam_g)
    assert step.success and step.stable and step.extra["fallback"] == reason
    np.testing.assert_allclose(step.positions, want.positions, atol=1e-9)
    assert step.positions[1, 0] > 0.05 * D  # off the plane


# -- the reach box and cold solves -----------------------------------------------------------------


def test_reach_box_holds_every_configuration_and_is_never_active(chain4, rng):
    _, model = chain4
    p = _params(0.02, 60.0)
    box = reach_box(model, p)
    n = 4
    np.testing.assert_allclose(box[: 3 * (n - 1)], np.repeat(np.arange(1, n) + 0.5, 3))
    np.testing.assert_allclose(box[3 * (n - 1) :], 1.5)
    # random chains of unit links and unit dipoles all lie inside it
    for _ in range(50):
        links = rng.normal(size=(n - 1, 3))
        links /= np.linalg.norm(links, axis=1, keepdims=True)
        dip = rng.normal(size=(n - 1, 3))
        dip /= np.linalg.norm(dip, axis=1, keepdims=True)
        x = np.concatenate([np.cumsum(links, axis=0).ravel(), dip.ravel()])
        assert np.all(np.abs(x) < box - 0.5)


def test_cold_solves_of_the_validation_path_match_continuation():
    """From the straight chain each load of the gimbal path reaches the equilibrium that the
    continuation reaches (it is unique there), in tens of IPOPT iterations, not hundreds (the
    reach box keeps the first steps physical)."""
    path = validation_path(VALIDATION, 10)
    solver = solver_for(path.robot, method="ipopt")
    angles = [0.0, 30.0, 45.0, 60.0, 75.0, 90.0]
    along = solve_path(solver, [path.params(a) for a in angles])
    for a, cont in zip(angles, along, strict=True):
        cold = solver.solve(path.params(a))
        assert cold.success and cold.stable and not cold.escaped_saddle
        assert cold.iterations < 60
        np.testing.assert_allclose(cold.positions, cont.positions, atol=1e-9)
    assert along[-1].tip[2] < -0.015  # the chain bends down by half its length


def test_validation_continuation_steps_take_the_newton_path():
    path = validation_path(VALIDATION, 10)
    solver = solver_for(path.robot)  # the default method
    assert solver.name == DEFAULT_METHOD
    eq = solver.solve(path.params(0.0))
    for a in range(1, 21):
        eq = continue_to(solver, path.params(a - 1.0), eq, path.params(float(a)))
        assert eq.success and eq.stable and not eq.snap
        assert eq.status == NEWTON_STATUS and eq.substeps == 1


# -- compiled code ------------------------------------------------------------------------------


@pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")
def test_compiled_methods_equal_the_graph_methods(methods4, reference4):
    cold_ref = reference4[0]
    for name, sx_name in (("ipopt-codegen", "ipopt"), ("newton-codegen", "newton")):
        solver = methods4[name]
        assert solver.codegen in ("compiled", "cached")
        assert "codegen" not in solver.solve(_params(0.02, 60.0)).extra
        sx = methods4[sx_name]
        x, lam, p = cold_ref.x, cold_ref.lam_g, _params(0.02, 60.0)
        for got, want in zip(solver.kkt(x, p, lam), sx.kkt(x, p, lam), strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        a = solver.solve(_params(0.02, 61.0), x, lam)
        b = sx.solve(_params(0.02, 61.0), x, lam)
        np.testing.assert_allclose(a.positions, b.positions, atol=1e-12)
        assert a.status == b.status and a.iterations == b.iterations


def test_compiled_methods_fall_back_without_a_compiler(chain4, reference4, monkeypatch):
    _, model = chain4
    monkeypatch.setenv("CC", "/nonexistent/cc")  # as CI hides it
    solver = make_method("newton-codegen", model)
    assert solver.codegen.startswith("unavailable") and "compiler" in solver.codegen
    eq = solver.solve(_params(0.02, 60.0))
    assert eq.success and eq.extra["codegen"] == solver.codegen
    np.testing.assert_allclose(eq.positions, reference4[0].positions, atol=1e-9)


def test_compile_cache_is_keyed_by_the_graph(tmp_path, monkeypatch):
    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path))
    x = ca.SX.sym("x", 2)
    f = ca.Function("tiny", [x], [ca.sin(x[0]) * x[1]])
    g = ca.Function("tiny", [x], [ca.cos(x[0]) * x[1]])
    a, a2, b = (codegen.compile_functions([h], "t") for h in (f, f, g))
    assert a == a2 and a != b and a.parent == tmp_path
    assert float(ca.external("tiny", str(b))([0.0, 2.0])) == pytest.approx(2.0)


# -- the pieces ------------------------------------------------------------------------------------


def test_reduced_hessian_matches_an_svd_null_space(rng):
    nx = 12
    h = rng.normal(size=(nx, nx))
    h = h + h.T
    for rows in (0, 4, 11):
        a = rng.normal(size=(rows, nx))
        if rows == 4:  # a dependent row: QR alone would miscount the rank
            a = np.vstack([a, a[0] + 2.0 * a[1]])
        v = reduced_hessian(h, a)
        z = np.linalg.svd(a)[2][np.linalg.matrix_rank(a) :].T if a.size else np.eye(nx)
        want = np.linalg.eigvalsh(z.T @ h @ z)[0]
        assert v.min_eigenvalue == pytest.approx(want, rel=1e-10)
        if a.size:
            np.testing.assert_allclose(a @ v.direction, 0.0, atol=1e-10)
        d = v.direction
        assert d @ h @ d == pytest.approx(want, rel=1e-8)
