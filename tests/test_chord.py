"""The compiled chord iteration and tangent prediction (magchain.solve.chord): the Python loop's
iterates bit for bit, the same reasons when it gives up, refused calls left to Python."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from magchain.models.factory import build_model
from magchain.solve import codegen
from magchain.solve.continuation import continue_to
from magchain.solve.kkt import DenseLU
from magchain.solve.methods import make_method
from magchain.solve.newton import CHORD_RATIO
from magchain.solve.stability import active_set

pytestmark = pytest.mark.skipif(codegen.compiler() is None, reason="no C compiler")


@pytest.fixture
def python_too(compiled_solver):
    """Runs a function with the compiled kernel and without: both results."""
    kernel = compiled_solver.chord_kernel

    def both(run):
        try:
            compiled_solver.chord_kernel = None
            py = run()
        finally:
            compiled_solver.chord_kernel = kernel
        return run(), py

    return both


def _path(compiled_solver, gimbal_path, angles):
    eq = compiled_solver.solve(gimbal_path.params(angles[0]))
    out = [eq]
    for a, b in itertools.pairwise(angles):
        eq = continue_to(compiled_solver, gimbal_path.params(a), eq, gimbal_path.params(b))
        out.append(eq)
    return out


def test_compiled_continuation_is_the_python_loop_bit_for_bit(
    compiled_solver, gimbal_path, python_too
):
    """Warm steps of 1° and of 15° (subdivided legs, true Newton steps after slow chord ones):
    every iterate, multiplier, eigenvalue and iteration count the same to the last bit."""
    angles = [0.0, 1.0, 2.0, 3.0, 18.0, 33.0, 48.0, 63.0, 78.0, 90.0]
    compiled, python = python_too(lambda: _path(compiled_solver, gimbal_path, angles))
    assert all(e.success and e.stable for e in compiled)
    for c, p in zip(compiled, python, strict=True):
        np.testing.assert_array_equal(c.x, p.x)
        np.testing.assert_array_equal(c.lam_g, p.lam_g)
        assert c.min_eigenvalue == p.min_eigenvalue
        assert (c.status, c.iterations, c.substeps) == (p.status, p.iterations, p.substeps)


def test_compiled_prediction_is_the_python_one_bit_for_bit(
    compiled_solver, gimbal_path, python_too
):
    pa, pb = gimbal_path.params(30.0), gimbal_path.params(32.0)
    eq = compiled_solver.solve(pa)
    compiled, python = python_too(lambda: compiled_solver.predict(eq.x, eq.lam_g, pa, pb))
    for c, p in zip(compiled, python, strict=True):
        np.testing.assert_array_equal(c, p)
    assert np.max(np.abs(compiled[0] - eq.x)) > 1e-3  # a prediction that moves


@pytest.fixture(scope="module")
def kkt_point(compiled_solver, gimbal_path):
    p = gimbal_path.params(30.0)
    eq = compiled_solver.solve(p)
    hess, jac, g = compiled_solver.kkt(eq.x, p, eq.lam_g)
    idx = np.flatnonzero(
        active_set(g, compiled_solver.model.lbg, eq.lam_g, compiled_solver.model.n_eq)
    )
    return p, eq, hess, jac, idx, compiled_solver.factor_kkt(hess, jac, idx)


def _both_loops(compiled_solver, p, x, lam, idx, lu, **settings):
    """The compiled and the Python iteration from (x, λ), with ``settings`` (newton_max_iter,
    newton_max_step) changed for both."""
    o = replace(compiled_solver.options, **settings)
    compiled = compiled_solver.chord_kernel(
        x, lam, p, idx, lu, o.newton_tol, o.newton_max_iter, o.newton_max_step, CHORD_RATIO
    )
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(compiled_solver, "options", o)
        python = compiled_solver._chord_iteration(p, x.copy(), lam.copy(), idx, lu)
    return compiled, python


@pytest.mark.parametrize(
    ("offset", "settings", "reason"),
    [
        (1e-3, {}, ""),
        (1e-3, {"newton_max_iter": 1}, "no convergence"),
        (1e-3, {"newton_max_step": 1e-6}, "step too long"),
        (np.nan, {}, "non-finite residual"),
    ],
)
def test_the_same_iterates_and_the_same_reason_to_give_up(
    compiled_solver, kkt_point, offset, settings, reason
):
    p, eq, _, _, idx, lu = kkt_point
    assert isinstance(lu, DenseLU)
    x = eq.x + offset * np.cos(np.arange(eq.x.size))  # off the equilibrium
    compiled, python = _both_loops(compiled_solver, p, x, eq.lam_g, idx, lu, **settings)
    assert compiled is not None and compiled[0] == python[0] == reason
    for c, q in zip(compiled[1:4], python[1:4], strict=True):
        np.testing.assert_array_equal(c, q)
    assert compiled[4] == python[4]
    if not reason:  # converged back to the equilibrium
        assert np.max(np.abs(compiled[1] - eq.x)) < 1e-8


def test_a_singular_fresh_matrix_is_the_same_reason(compiled_solver, kkt_point):
    """Two copies of one active row: the chord step (another matrix's factors) is too long, the
    fresh KKT matrix that should replace it singular, in C as in Python."""
    p, eq, hess, jac, idx, _ = kkt_point
    twice = np.array([idx[0], idx[0]])
    lu = compiled_solver.factor_kkt(hess, jac, idx[:2])
    x = eq.x + 1e-2 * np.cos(np.arange(eq.x.size))
    compiled, python = _both_loops(compiled_solver, p, x, eq.lam_g, twice, lu, newton_max_step=1e-3)
    assert compiled is not None and compiled[0] == python[0] == "singular KKT matrix"


def test_calls_out_of_range_are_refused_and_left_to_python(compiled_solver, kkt_point):
    p, eq, hess, jac, idx, lu = kkt_point
    o, k = compiled_solver.options, compiled_solver.chord_kernel
    args = (o.newton_tol, o.newton_max_iter, o.newton_max_step, CHORD_RATIO)
    assert k(eq.x[:-1], eq.lam_g, p, idx, lu, *args) is None  # wrong sizes
    assert k(eq.x, eq.lam_g, p, idx[:-1], lu, *args) is None  # factors of another size
    bad = idx.copy()
    bad[-1] = eq.lam_g.size  # not a constraint
    assert k(eq.x, eq.lam_g, p, bad, lu, *args) is None
    too_many = np.arange(compiled_solver.model.nx + 1)
    assert k.predict(hess, jac, too_many, eq.x, eq.lam_g, p, p) is None


def test_without_the_step_library_the_python_loop_runs(gimbal_path, monkeypatch, tmp_path, request):
    monkeypatch.setenv("MAGCHAIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("MAGCHAIN_COMPILE", "on")

    def fail(parts, name, salt=""):
        if name == "magchain_solver":
            raise codegen.CodegenUnavailable("compiler failed: on purpose")
        return real(parts, name, salt)

    real = codegen.compile_parts
    monkeypatch.setattr(codegen, "compile_parts", fail)
    codegen.second_order_kernel.cache_clear()  # the process's kernel, rebuilt after the test
    request.addfinalizer(codegen.second_order_kernel.cache_clear)
    model = build_model(gimbal_path.robot)
    funcs, why, _ = codegen.newton_functions(model)
    assert not why
    step = codegen.solver_library()
    assert step is None and codegen.chord_kernel(model, funcs, step) is None
    solver = make_method("newton", model)
    assert solver.codegen == "compiled"
    assert solver.chord_kernel is solver.descent_kernel is solver.test_kernel is None
