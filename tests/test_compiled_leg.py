"""A continuation leg in one compiled call (magchain.solve.chord.ChordKernel.leg): the default
method's leg accepted at once, bit for bit, with the default second-order test on the KKT matrices
it returns, or for a study that needs only the stability verdicts the Cholesky certificate; every
other leg left to the default way."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from magchain.models.base import PARAM_SLICES
from magchain.solve import codegen
from magchain.solve.chord import LEG_REASONS, LEG_SETTINGS, LegOutcome
from magchain.solve.continuation import ContinuationOptions, continue_to
from magchain.solve.newton import NEWTON_STATUS
from magchain.solve.stability import STABLE_EIGENVALUE, active_set

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")

VERDICTS = ContinuationOptions(eigenvalue=False)


def _walk(compiled_solver, gimbal_path, angles, options):
    eq = compiled_solver.solve(gimbal_path.params(angles[0]))
    out = [eq]
    for a, b in itertools.pairwise(angles):
        eq = continue_to(compiled_solver, gimbal_path.params(a), eq, gimbal_path.params(b), options)
        out.append(eq)
    return out


def _leg(compiled_solver, eq, pa, pb, jump_tol=0.25, certify=True):
    return compiled_solver.chord_kernel.leg(
        eq.x,
        eq.lam_g,
        pa,
        pb,
        compiled_solver.model.n_eq,
        compiled_solver._leg_settings(jump_tol, certify),
        compiled_solver.options.newton_max_iter,
    )


def test_verdicts_only_continuation_is_the_default_one_bit_for_bit(compiled_solver, gimbal_path):
    """Steps of 1° (each one compiled leg) and of 15° (subdivided the default way): the same
    shapes, multipliers, energies, statuses and iteration counts to the last bit; a compiled
    leg's eigenvalue is not computed."""
    angles = [0.0, 1.0, 2.0, 3.0, 4.0, 19.0, 34.0, 35.0, 36.0, 51.0, 66.0, 81.0, 90.0]
    fast = _walk(compiled_solver, gimbal_path, angles, VERDICTS)
    default = _walk(compiled_solver, gimbal_path, angles, None)
    compiled = 0
    for f, d in zip(fast, default, strict=True):
        assert f.success and f.stable
        np.testing.assert_array_equal(f.x, d.x)
        np.testing.assert_array_equal(f.lam_g, d.lam_g)
        np.testing.assert_array_equal(f.positions, d.positions)
        np.testing.assert_array_equal(f.tip, d.tip)
        assert f.energy == d.energy
        assert (f.status, f.iterations, f.substeps, f.snap) == (
            d.status,
            d.iterations,
            d.substeps,
            d.snap,
        )
        compiled += bool(np.isnan(f.min_eigenvalue))
    assert compiled >= 5  # the 1° steps took the compiled leg
    assert all(f.extra == d.extra for f, d in zip(fast, default, strict=True))


def test_a_certified_leg_is_a_minimum_by_the_full_test(compiled_solver, gimbal_path):
    """The certificate proves the reduced Hessian's smallest eigenvalue above
    10 STABLE_EIGENVALUE: the full test of every compiled leg's result agrees."""
    eq = compiled_solver.solve(gimbal_path.params(40.0))
    for a in np.arange(40.0, 50.0, 1.0):
        pa, pb = gimbal_path.params(a), gimbal_path.params(a + 1.0)
        done = _leg(compiled_solver, eq, pa, pb)
        assert isinstance(done, LegOutcome)
        verdict = compiled_solver.stability(done.x, pb, done.lam)
        assert verdict.stable and verdict.min_eigenvalue > 10.0 * STABLE_EIGENVALUE
        eq = continue_to(compiled_solver, pa, eq, pb, VERDICTS)
        np.testing.assert_array_equal(eq.x, done.x)
        assert eq.status == NEWTON_STATUS and np.isnan(eq.min_eigenvalue)


def test_a_kept_matrix_serves_only_the_start_it_belongs_to(compiled_solver, gimbal_path):
    """After a leg, the kernel keeps its solution's KKT matrix for the next leg; a leg from any
    other start (here: the same start again) evaluates its own, and lands where a first call
    does."""
    pa, pb, pc = (gimbal_path.params(a) for a in (20.0, 21.0, 22.0))
    eq = compiled_solver.solve(pa)
    first = _leg(compiled_solver, eq, pa, pb)
    again = _leg(compiled_solver, eq, pa, pb)  # the kept matrix is pb's: not used
    assert isinstance(first, LegOutcome) and isinstance(again, LegOutcome)
    np.testing.assert_array_equal(first.x, again.x)
    nxt = continue_to(
        compiled_solver, pb, continue_to(compiled_solver, pa, eq, pb), pc
    )  # the default way
    step = _leg(compiled_solver, replace(eq, x=again.x, lam_g=again.lam), pb, pc)
    assert isinstance(step, LegOutcome)
    np.testing.assert_array_equal(step.x, nxt.x)


def test_a_leg_that_lands_too_far_from_the_prediction_is_left_to_subdivision(
    compiled_solver, gimbal_path
):
    """With a jump tolerance no leg meets, the compiled leg declines (status 5) and the
    default continuation subdivides: the result is the default one bit for bit."""
    pa, pb = gimbal_path.params(10.0), gimbal_path.params(11.0)
    eq = compiled_solver.solve(pa)
    assert _leg(compiled_solver, eq, pa, pb, jump_tol=1e-12) == 5
    assert "prediction" in LEG_REASONS[5]
    tight = ContinuationOptions(jump_tol=1e-12, max_depth=2)
    fast = continue_to(compiled_solver, pa, eq, pb, replace(tight, eigenvalue=False))
    default = continue_to(compiled_solver, pa, eq, pb, tight)
    np.testing.assert_array_equal(fast.x, default.x)
    assert (fast.substeps, fast.snap) == (default.substeps, default.snap)
    assert fast.substeps > 1


def test_loads_symmetric_about_the_base_axis_are_left_to_the_full_test(
    compiled_solver, gimbal_path
):
    """No magnet, gravity along the base and a field against the chain's moments: it buckles,
    and the rotation of the bent shape about the axis costs no energy, so no certificate
    exists. The compiled leg declines and the default test (modulo the rotation) gives the
    verdict."""
    p = gimbal_path.params(0.0).copy()
    u = p[PARAM_SLICES["base_dir"]]
    p[PARAM_SLICES["mag_mom"]] = 0.0
    p[PARAM_SLICES["field"]] = -0.03 * u
    p[PARAM_SLICES["gravity"]] = 9.81 * u
    q = p.copy()
    q[PARAM_SLICES["field"]] = -0.0315 * u
    eq = compiled_solver.solve(p)
    sym = compiled_solver.symmetry_generator(eq.x, p)
    assert eq.success and eq.stable and sym is not None and np.linalg.norm(sym) > 1.0
    assert _leg(compiled_solver, eq, p, q) == 4  # the certificate proves nothing
    fast = continue_to(compiled_solver, p, eq, q, VERDICTS)
    default = continue_to(compiled_solver, p, eq, q)
    np.testing.assert_array_equal(fast.x, default.x)
    assert fast.stable and default.stable
    assert fast.min_eigenvalue == default.min_eigenvalue  # computed, modulo the rotation


def test_refused_calls_and_no_kernel_take_the_default_way(compiled_solver, gimbal_path):
    pa, pb = gimbal_path.params(5.0), gimbal_path.params(6.0)
    eq = compiled_solver.solve(pa)
    k = compiled_solver.chord_kernel
    short = np.zeros(len(LEG_SETTINGS) - 1)
    assert k.leg(eq.x[:-1], eq.lam_g, pa, pb, compiled_solver.model.n_eq, short, 10) == 6
    assert k.leg(eq.x, eq.lam_g, pa, pb, compiled_solver.model.n_eq, short, 10) == 6
    default = continue_to(compiled_solver, pa, eq, pb)
    try:
        compiled_solver.chord_kernel = None
        assert compiled_solver.compiled_leg(pa, eq, pb, 0.25, True) is None
        assert compiled_solver.compiled_leg(pa, eq, pb, 0.25, False) is None
        python = continue_to(compiled_solver, pa, eq, pb, VERDICTS)
    finally:
        compiled_solver.chord_kernel = k
    np.testing.assert_array_equal(python.x, default.x)
    assert python.min_eigenvalue == default.min_eigenvalue  # the full test ran


def test_solve_with_the_verdicts_only_gives_the_same_shapes(problems_dir, monkeypatch):
    """``mc.solve(scene, eigenvalues=False)`` on the all-pairs dipole model: the same shapes and
    verdicts as the default solve, bit for bit; the steps whose last leg was certified report
    no eigenvalue (null in the JSON)."""
    import json

    import magchain as mc
    from magchain.cache import BuildCache
    from magchain.scenes import ladder, solvers

    monkeypatch.setenv("MAGCHAIN_COMPILE", "on")
    for module in (solvers, ladder):  # not the solvers an earlier test built interpreted
        name = "_RUNG_SOLVERS" if module is ladder else "_SOLVERS"
        monkeypatch.setattr(module, name, BuildCache())
    scene = mc.load_scene(problems_dir / "validation_down.toml")
    full = mc.solve(scene, fidelity="full")
    lean = mc.solve(scene, fidelity="full", eigenvalues=False)
    for f, v in zip(full.steps, lean.steps, strict=True):
        np.testing.assert_array_equal(f.positions, v.positions)
        assert (f.stable, f.success, f.substeps) == (v.stable, v.success, v.substeps)
    assert lean.steps[1].extra["codegen"] == "compiled"
    assert np.isfinite(lean.steps[0].min_eigenvalue)  # the cold solve's full test
    assert any(np.isnan(s.min_eigenvalue) for s in lean.steps[1:])
    assert all(np.isfinite(s.min_eigenvalue) for s in full.steps)
    steps = json.loads(lean.to_json())["steps"]
    assert [s["min_eigenvalue"] is None for s in steps] == [
        bool(np.isnan(s.min_eigenvalue)) for s in lean.steps
    ]


def test_the_default_leg_returns_the_kkt_matrices_the_python_step_evaluates(
    compiled_solver, gimbal_path
):
    """Without the certificate, the call returns the KKT function's Hessian, Jacobian and g at
    the solution, and the active rows: the values the Python step evaluates there, bit for bit,
    and the ones the compiled_solver keeps for the next step's prediction."""
    pa, pb = gimbal_path.params(50.0), gimbal_path.params(51.0)
    eq = compiled_solver.solve(pa)
    done = _leg(compiled_solver, eq, pa, pb, certify=False)
    assert isinstance(done, LegOutcome) and done.kkt is not None
    hess, jac, g = compiled_solver.kkt(done.x, pb, done.lam)
    for got, want in zip(done.kkt, (hess, jac, g), strict=True):
        np.testing.assert_array_equal(got, want)
    rows = np.flatnonzero(
        active_set(g, compiled_solver.model.lbg, done.lam, compiled_solver.model.n_eq)
    )
    np.testing.assert_array_equal(done.rows, rows)
    step = continue_to(compiled_solver, pa, eq, pb)
    assert step.status == NEWTON_STATUS and np.isfinite(step.min_eigenvalue)
    kept = compiled_solver.kept_kkt(step.x, pb, step.lam_g)
    assert kept is not None
    for got, want in zip(kept, (hess, jac, g), strict=True):
        np.testing.assert_array_equal(got, want)
    assert compiled_solver.stability(step.x, pb, step.lam_g).min_eigenvalue == step.min_eigenvalue


def _newton_on_both_ways(compiled_solver, p, x, lam, active, hess, jac):
    """``NewtonSolver._newton_on`` with the rest of the step in one compiled call
    (``magchain_newton``) and with it refused (the chord iteration alone in C, the checks,
    evaluations and test in Python), and what each left kept."""
    out = []
    for compiled in (True, False):
        with pytest.MonkeyPatch.context() as mp:
            if not compiled:
                mp.setattr(type(compiled_solver.chord_kernel), "newton", lambda *a, **k: None)
            found = compiled_solver._newton_on(p, x.copy(), lam.copy(), active, hess, jac, False)
            out.append((found, compiled_solver._last_kkt))
    return out


@pytest.mark.parametrize("case", ["converges", "no convergence", "an open pair held shut"])
def test_the_compiled_newton_step_is_the_python_one_bit_for_bit(compiled_solver, gimbal_path, case):
    """From 1e-4 off an equilibrium: the same solution, eigenvalue, kept KKT matrices and
    shape; the same reason to give up when the iterations run out, and when an open pair is
    forced into the active set (its contact is far: the steps are too long)."""
    p = gimbal_path.params(30.0)
    eq = compiled_solver.solve(p)
    hess, jac, g = compiled_solver.kkt(eq.x, p, eq.lam_g)
    active = active_set(g, compiled_solver.model.lbg, eq.lam_g, compiled_solver.model.n_eq)
    x = eq.x + 1e-4 * np.cos(np.arange(eq.x.size))
    if case == "an open pair held shut":
        gap = np.where(active, np.inf, g - compiled_solver.model.lbg)
        active = active.copy()
        active[int(np.argmin(gap))] = True  # the nearest open pair, held at contact
    options = compiled_solver.options
    try:
        if case == "no convergence":
            compiled_solver.options = replace(options, newton_max_iter=1)
        (c, c_last), (q, q_last) = _newton_on_both_ways(
            compiled_solver, p, x, eq.lam_g, active, hess, jac
        )
    finally:
        compiled_solver.options = options
    assert c[1] == q[1]
    if case == "converges":
        (co, cv, cs), (qo, qv, qs) = c[0], q[0]
        np.testing.assert_array_equal(co.x, qo.x)
        np.testing.assert_array_equal(co.lam_g, qo.lam_g)
        assert (co.f, co.iterations, cv.min_eigenvalue) == (qo.f, qo.iterations, qv.min_eigenvalue)
        np.testing.assert_array_equal(cv.direction, qv.direction)
        for k in ("positions", "dipoles", "tip", "g"):
            np.testing.assert_array_equal(cs[k], qs[k])
        assert cs["energy"] == qs["energy"]
        for a, b in zip(c_last, q_last, strict=True):
            np.testing.assert_array_equal(a, b)
    elif case == "no convergence":
        assert c[1] == "no convergence" and c[0] is None and c[2] is None
    else:
        assert c[1] == "step too long" and c[0] is None and c[2] is None
