"""The second-order test compiled (magchain.solve.second_order): the Python test's eigenvalue and
direction bit for bit, the cases the Python test handles otherwise refused, a kernel that
disagrees never used again, and the compiled default method's verdicts unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from magchain.bench.loads import validation_path
from magchain.models.factory import build_model
from magchain.solve import codegen, stability
from magchain.solve.continuation import continue_to
from magchain.solve.methods import make_method

VALIDATION = Path(__file__).resolve().parents[1] / "problems" / "validation_down.toml"


@pytest.fixture(scope="module")
def kernel():
    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    k = codegen.second_order_kernel()
    assert k is not None
    return k


def _bits(x) -> bytes:
    return np.asarray(x, dtype=float).tobytes()


@pytest.mark.parametrize(("nx", "na"), [(6, 2), (12, 4), (24, 9), (54, 18), (54, 31), (90, 30)])
def test_the_compiled_test_is_the_python_one_bit_for_bit(kernel, rng, nx, na):
    """Random symmetric-or-not Hessians and constraint rows, dense and with zero columns (as
    the chain's Jacobians have): the same smallest eigenvalue and direction to the last bit."""
    for trial in range(6):
        h = rng.normal(size=(nx, nx))
        a = rng.normal(size=(na, nx))
        if trial % 2:
            a[:, rng.integers(0, nx, nx // 4)] = 0.0
        got = kernel(h, a, stability._RANK_TOL)
        want = stability._full_test(h, a)
        assert got is not None
        assert _bits(got[0]) == _bits(want[0])
        assert _bits(got[1]) == _bits(want[1])
        assert abs(np.linalg.norm(got[1]) - 1.0) < 1e-12


def test_the_cases_the_python_test_takes_otherwise_are_refused(kernel, rng):
    """Dependent rows (the Python test's SVD null space), a null space of one direction or
    none, and no rows at all: the kernel refuses, and reduced_hessian still gives the Python
    verdict."""
    h = rng.normal(size=(12, 12))
    h = h + h.T
    a = rng.normal(size=(4, 12))
    dependent = np.vstack([a, a[0]])
    for rows in (dependent, rng.normal(size=(11, 12)), rng.normal(size=(12, 12)), a[:0]):
        assert kernel(h, rows, stability._RANK_TOL) is None
        want = stability.reduced_hessian(h, rows)
        got = stability.reduced_hessian(h, rows, kernel=kernel)
        assert _bits(got.min_eigenvalue) == _bits(want.min_eigenvalue)
        assert got.stable == want.stable


def test_a_kernel_that_disagrees_is_not_used_again(rng, monkeypatch):
    """A kernel whose first result differs from the Python test's by one bit: the Python
    result is returned, and the kernel is never called again."""
    if codegen.compiler() is None:
        pytest.skip("no C compiler")
    step = codegen.solver_library()
    from magchain.solve.second_order import SecondOrderKernel

    fresh = SecondOrderKernel(step)
    calls = []
    real = SecondOrderKernel.__call__

    def off_by_one_bit(self, hess, a, rank_tol):
        calls.append(1)
        w, d = real(self, hess, a, rank_tol)
        return np.nextafter(w, np.inf), d

    monkeypatch.setattr(SecondOrderKernel, "__call__", off_by_one_bit)
    h = rng.normal(size=(12, 12))
    a = rng.normal(size=(4, 12))
    want = stability.reduced_hessian(h, a)
    got = stability.reduced_hessian(h, a, kernel=fresh)
    assert fresh.verified is False and len(calls) == 1
    assert _bits(got.min_eigenvalue) == _bits(want.min_eigenvalue)
    stability.reduced_hessian(h, a, kernel=fresh)
    assert len(calls) == 1


def test_the_compiled_method_tests_with_the_kernel_and_the_same_verdicts(kernel, monkeypatch):
    """The compiled default method carries the kernel (the interpreted one does not); a cold
    solve and a continuation of 1° steps give the same eigenvalues to the last bit with it
    and without it."""
    path = validation_path(VALIDATION)
    model = build_model(path.robot)
    monkeypatch.setenv("MAGCHAIN_COMPILE", "off")
    assert make_method("newton", model).test_kernel is None
    monkeypatch.setenv("MAGCHAIN_COMPILE", "on")
    with_kernel, without = make_method("newton", model), make_method("newton", model)
    assert with_kernel.test_kernel is kernel
    without.test_kernel = None
    runs = []
    for solver in (with_kernel, without):
        eq = solver.solve(path.params(40.0))
        eigenvalues = [eq.min_eigenvalue]
        for a in range(41, 46):
            eq = continue_to(solver, path.params(a - 1.0), eq, path.params(float(a)))
            eigenvalues.append(eq.min_eigenvalue)
        runs.append((eigenvalues, eq.x))
    assert _bits(runs[0][0]) == _bits(runs[1][0])
    assert _bits(runs[0][1]) == _bits(runs[1][1])
    assert kernel.verified is True
