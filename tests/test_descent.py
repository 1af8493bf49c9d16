"""Projected Newton descent, the Newton method's cold solve: it finds the minima IPOPT finds, on
closed-form problems and on the chain, and hands every case it does not model to IPOPT."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from magchain.bench.loads import uniform_path, validation_path
from magchain.models.base import pack_params
from magchain.models.factory import build_model
from magchain.robots import BallChain
from magchain.scene import Base, Environment, UniformField
from magchain.scenes.solvers import solver_for
from magchain.solve.descent import PROJECTION_TOL, descend, descent_pays
from magchain.solve.fastcall import DenseCall
from magchain.solve.forward import ForwardSolver, SolverOptions, kernel_graph, model_functions
from magchain.solve.methods import make_method
from magchain.solve.newton import DESCENT_STATUS

VALIDATION = Path(__file__).resolve().parents[1] / "problems" / "validation_down.toml"
"""The shipped validation scene (robot, base, magnet of the load paths)."""

D, BR = 3.175e-3, 1.32


def _sphere_quadratic(q: np.ndarray, b: np.ndarray | None = None):
    """f = ½xᵀQx + bᵀx on |x|² = 1 (the problem's first-order and Hessian callables)."""
    b = np.zeros(q.shape[0]) if b is None else b

    def constraints(x):
        return np.array([x @ x - 1.0]), 2.0 * x[None, :], np.zeros(0)

    def objective(x):
        return np.array([0.5 * x @ q @ x + b @ x]), q @ x + b

    def hessian(x, lam):
        return q + 2.0 * lam[0] * np.eye(q.shape[0])

    return constraints, objective, hessian


def _run(constraints, objective, hessian, x0, **kw):
    opts = {"tol": 1e-12, "max_iter": 100, "max_step": 4.0, "slack_tol": 1e-7} | kw
    return descend(np.asarray(x0, dtype=float), constraints, objective, hessian, **opts)


def test_quadratic_on_the_sphere_reaches_the_lowest_eigenvector(rng):
    """The minimum of xᵀQx on the unit sphere is the eigenvector of the smallest eigenvalue,
    with multiplier −λ_min/2; the start is infeasible and Q indefinite, so the projection and the
    regularization both work."""
    m = rng.normal(size=(6, 6))
    q = m + m.T
    w, v = np.linalg.eigh(q)
    d = _run(*_sphere_quadratic(q), 3.0 * rng.normal(size=6))
    assert d.converged
    assert abs(abs(d.x @ v[:, 0]) - 1.0) < 1e-10
    assert d.f == pytest.approx(0.5 * w[0], abs=1e-12)
    assert d.lam[0] == pytest.approx(-0.5 * w[0], rel=1e-9)
    assert abs(d.x @ d.x - 1.0) <= PROJECTION_TOL


def test_descent_starting_on_a_saddle_leaves_only_with_a_gradient(rng):
    """Started exactly on a stationary point that is not the minimum, the gradient is zero and
    the descent stops there (the caller's stability test must judge it); a linear term breaks the
    tie and the descent then finds the minimum a brute-force scan of the circle finds."""
    q = np.diag([1.0, -2.0])
    d = _run(*_sphere_quadratic(q), [1.0, 0.0])
    assert d.converged and d.iterations == 0 and np.allclose(d.x, [1.0, 0.0])
    b = np.array([0.3, 0.1])
    d = _run(*_sphere_quadratic(q, b), [1.0, 0.0])
    t = np.linspace(0.0, 2.0 * np.pi, 200_001)
    pts = np.stack([np.cos(t), np.sin(t)], axis=1)
    f = 0.5 * np.einsum("ij,jk,ik->i", pts, q, pts) + pts @ b
    assert d.converged and d.f == pytest.approx(f.min(), abs=1e-9)
    assert np.linalg.norm(d.x - pts[np.argmin(f)]) < 1e-4


def test_descent_reports_an_inequality_it_runs_into():
    """A slack that goes negative on the way ends the descent with its reason."""
    q = np.diag([1.0, -2.0])
    cons, obj, h = _sphere_quadratic(q, np.array([0.0, 0.1]))

    def constraints(x):
        c, a, _ = cons(x)
        return c, a, np.array([x[1] + 0.5])  # y >= -0.5, but the minimum has y = -1

    d = _run(constraints, obj, h, [1.0, 0.0])
    assert not d.converged and d.reason == "an inequality becomes active"


def test_iteration_limit_is_reported(rng):
    m = rng.normal(size=(5, 5))
    d = _run(*_sphere_quadratic(m + m.T), rng.normal(size=5), max_iter=1)
    assert not d.converged and d.reason == "no convergence"


# -- on the chain -----------------------------------------------------------------------------


@pytest.mark.parametrize("angle", [0.0, 45.0, 90.0])
def test_cold_solves_of_the_validation_path_equal_ipopt(angle):
    """Along the gimbal path the cold Newton solve is the descent, and lands on IPOPT's tight
    solution (1e-12) with the same eigenvalue, in fewer iterations."""
    path = validation_path(VALIDATION, 10)
    newton = solver_for(path.robot)
    ref = ForwardSolver(newton.model, SolverOptions(tol=1e-12))
    p = path.params(angle)
    eq, want = newton.solve(p), ref.solve(p)
    assert eq.status == DESCENT_STATUS and "fallback" not in eq.extra
    assert eq.success and eq.stable and want.stable
    np.testing.assert_allclose(eq.positions, want.positions, atol=1e-10)
    assert eq.min_eigenvalue == pytest.approx(want.min_eigenvalue, rel=1e-6)
    assert eq.iterations < want.iterations
    assert eq.energy["total"] == pytest.approx(want.energy["total"], rel=1e-12)


@pytest.mark.parametrize("spheres", [10, 20])
def test_the_descents_hessian_is_the_kkt_functions_first_output_bit_for_bit(
    spheres, rng, monkeypatch
):
    """The Python descent evaluates the model's ``hessian`` function, the KKT function's
    Hessian without its other outputs: the same bits at random points and multipliers, for
    the graph with the kernels inlined (10 spheres, interpreted) and the one that calls them
    (20)."""
    monkeypatch.setenv("MAGCHAIN_COMPILE", "off")
    path = validation_path(VALIDATION, 10) if spheres == 10 else uniform_path(VALIDATION, 20)
    model = build_model(path.robot)
    funcs = model_functions(model)
    assert kernel_graph(model) == (spheres == 20)
    hessian, kkt = DenseCall(funcs["hessian"]), DenseCall(funcs["kkt"])
    p, one = path.params(30.0), np.ones(1)
    for _ in range(4):
        x = model.initial(p) + 0.2 * rng.normal(size=model.nx)
        lam = rng.normal(size=model.g.numel())
        (h,) = hessian(x, p, one, lam)
        assert np.count_nonzero(h) > model.nx
        np.testing.assert_array_equal(h, kkt(x, p, one, lam)[0])


def test_problems_where_the_descent_does_not_pay_go_to_ipopt_directly():
    """A 30-sphere chain (174 variables, 58 equalities) is past the descent's size: the cold
    solve is IPOPT's own, with no fallback recorded, and equals the ``ipopt`` method's."""
    path = uniform_path(VALIDATION, 30)
    newton = solver_for(path.robot)
    assert not descent_pays(newton.model.nx, newton.model.n_eq)
    assert descent_pays(54, 18)  # the validation chain
    p = path.params(30.0)
    eq = newton.solve(p)
    want = make_method("ipopt", newton.model).solve(p)
    assert eq.status == "Solve_Succeeded" and "fallback" not in eq.extra
    np.testing.assert_array_equal(eq.positions, want.positions)


def test_saddle_by_symmetry_is_handed_to_ipopt():
    """The straight chain in a field against it is stationary: the descent stops on it, the test
    calls it a saddle, and IPOPT (with the escape) takes over."""
    robot = BallChain.from_remanence(4, D, BR)
    newton = solver_for(robot)
    field = UniformField(0.05, (-1.0, 0.0, 0.0))
    p = pack_params(Base(), Environment(field=field))
    kept = newton.solve(p, escape=False)
    assert kept.extra["fallback"] == "descent: not a minimum"
    assert kept.success and not kept.stable
    out = newton.solve(p)
    assert out.stable and out.escaped_saddle and out.energy["total"] < kept.energy["total"]


def test_cold_solve_onto_a_contact_is_handed_to_ipopt():
    """Three bare spheres in 50 mT at 170° in the xy plane rest on the catheter behind the base:
    the descent runs into the catheter's inequality and IPOPT solves with the contact."""
    robot = BallChain.from_remanence(3, D, BR)
    newton, ipopt = solver_for(robot), solver_for(robot, method="ipopt")
    a = math.radians(170.0)
    p = pack_params(Base(), Environment(field=UniformField(0.05, (math.cos(a), math.sin(a), 0.0))))
    eq = newton.solve(p)
    assert eq.success and eq.stable
    assert eq.extra["fallback"] == "descent: an inequality becomes active"
    want = ipopt.solve(p)
    np.testing.assert_allclose(eq.positions, want.positions, atol=1e-9)
    assert abs(newton.evaluate(eq.x, p)["g"][-1]) < 1e-7  # on the catheter


@pytest.fixture
def compiled_pair(monkeypatch):
    """The default method compiled, with the Python descent (``compiled_descent=False``) and
    with the compiled one (the default)."""
    from magchain.solve import codegen

    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    monkeypatch.setenv("MAGCHAIN_COMPILE", "on")

    def pair(robot):
        from magchain.models.factory import build_model

        model = build_model(robot)
        python = make_method("newton", model, SolverOptions(compiled_descent=False))
        compiled = make_method("newton", model)
        assert python.descent_kernel is None and compiled.descent_kernel is not None
        return python, compiled

    return pair


def _same(a, b):
    """Two cold solves' results the same bit for bit."""
    assert a.status == b.status == DESCENT_STATUS
    assert a.iterations == b.iterations and a.stable == b.stable
    np.testing.assert_array_equal(b.x, a.x)
    np.testing.assert_array_equal(b.lam_g, a.lam_g)
    np.testing.assert_array_equal(b.positions, a.positions)
    assert b.min_eigenvalue == a.min_eigenvalue


@pytest.mark.parametrize("angle", [0.0, 30.0, 60.0, 90.0, 120.0])
def test_the_compiled_descent_is_the_python_one_bit_for_bit(compiled_pair, angle):
    """The compiled descent (the default) takes the Python descent's steps to the last bit:
    iterates, multipliers, eigenvalue; its first solve is the check that they agree."""
    path = validation_path(VALIDATION)
    python, compiled = compiled_pair(path.robot)
    kernel = compiled.descent_kernel
    assert kernel.verified is None
    p = path.params(angle)
    a, b = python.solve(p), compiled.solve(p)
    assert kernel.verified is True
    _same(a, b)
    _same(python.solve(path.params(angle + 5.0)), compiled.solve(path.params(angle + 5.0)))


def test_a_compiled_descent_that_disagrees_is_not_used_again(compiled_pair, monkeypatch):
    """Where the compiled descent's first result is not the Python one's (here: made so), the
    Python result is returned and the kernel is never called again."""
    path = validation_path(VALIDATION)
    python, compiled = compiled_pair(path.robot)
    kernel = compiled.descent_kernel
    calls = []
    real = type(kernel).__call__

    def off_by_one_bit(self, x0, p, **kw):
        calls.append(1)
        d = real(self, x0, p, **kw)
        return dataclasses.replace(d, x=np.nextafter(d.x, np.inf))

    monkeypatch.setattr(type(kernel), "__call__", off_by_one_bit)
    p = path.params(30.0)
    _same(python.solve(p), compiled.solve(p))
    assert kernel.verified is False and len(calls) == 1
    _same(python.solve(path.params(50.0)), compiled.solve(path.params(50.0)))
    assert len(calls) == 1


def test_numpy_blas_is_found():
    """The compiled descent's products need NumPy's own CBLAS routines (its wheels bundle an
    ILP64 OpenBLAS); without them it would silently fall back to the Python descent."""
    from magchain.solve.kernels import numpy_blas_pointers

    pointers = numpy_blas_pointers()
    assert len(pointers) == 4 and all(pointers) and len(set(pointers)) == 4


def test_the_compiled_descent_gives_up_for_the_python_reasons(compiled_pair):
    """The same reason to hand a solve to IPOPT: the iteration limit, and an inequality the
    descent runs into (three spheres pushed onto the catheter)."""
    path = validation_path(VALIDATION)
    python, compiled = compiled_pair(path.robot)
    compiled.descent_kernel.verified = True  # the kernel's own result, not the Python check's
    p = path.params(60.0)
    x0 = python.initial(p)
    for solver in (python, compiled):
        found, reason = solver.descend(p, x0, max_iter=2)
        assert found is None and reason == "descent: no convergence"
    python, compiled = compiled_pair(BallChain.from_remanence(3, D, BR))
    compiled.descent_kernel.verified = True
    a = math.radians(170.0)
    p = pack_params(Base(), Environment(field=UniformField(0.05, (math.cos(a), math.sin(a), 0.0))))
    reasons = {s.descend(p, s.initial(p))[1] for s in (python, compiled)}
    assert reasons == {"descent: an inequality becomes active"}


def test_the_compiled_descent_without_compiled_functions_is_the_python_one(monkeypatch):
    """Interpreted (compile policy off, or no compiler): there is no kernel and the Python
    descent solves, the same result as with ``compiled_descent=False``."""
    monkeypatch.setenv("MAGCHAIN_COMPILE", "off")
    path = validation_path(VALIDATION)
    from magchain.models.factory import build_model

    model = build_model(path.robot)
    default = make_method("newton", model)
    python = make_method("newton", model, SolverOptions(compiled_descent=False))
    assert default.descent_kernel is None
    p = path.params(30.0)
    np.testing.assert_array_equal(default.solve(p).x, python.solve(p).x)


def test_the_compiled_descent_on_a_chain_with_more_pairs_than_variables(compiled_pair):
    """16 spheres: 120 inequalities against 90 variables (the work arrays are laid out
    by constraints as well as by variables): the Python results bit for bit."""
    path = uniform_path(VALIDATION, 16)
    python, compiled = compiled_pair(path.robot)
    model = python.model
    assert model.lbg.shape[0] - model.n_eq > model.nx
    for angle in (30.0, 90.0):
        p = path.params(angle)
        _same(python.solve(p), compiled.solve(p))
    assert compiled.descent_kernel.verified is True
