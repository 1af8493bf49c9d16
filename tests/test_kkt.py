"""The KKT linear algebra of long chains: the stability certificate, the sparse KKT solve, the
constrained response, and continuation with them against the dense tests they replace."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse.linalg

from magchain.bench.loads import uniform_path
from magchain.solve import stability
from magchain.solve.continuation import solve_path
from magchain.solve.kkt import KKTPattern, constrained_response, independent_rows, kkt_factor
from magchain.solve.stability import (
    CERTIFY_MIN_NX,
    SPARSE_MIN_NX,
    certify_stable,
    null_space,
    reduced_hessian,
)

VALIDATION = Path(__file__).resolve().parents[1] / "problems" / "validation_down.toml"
"""The shipped validation scene (robot, base, magnet of the load paths)."""


def _banded_problem(rng, nx: int, na: int, width: int, lowest: float):
    """A banded symmetric H (half-bandwidth ``width``) and banded rows A (na, nx) whose reduced
    Hessian has smallest eigenvalue ``lowest``, and whose H itself is indefinite."""
    a = np.zeros((na, nx))
    for i in range(na):
        j = (i * (nx - 4)) // na
        a[i, j : j + 4] = rng.normal(size=4)
    h = np.zeros((nx, nx))
    for k in range(width + 1):
        v = rng.normal(size=nx - k) * (0.3 if k else 1.0)
        h += np.diag(v, k) + (np.diag(v, -k) if k else 0.0)
    z = null_space(a, nx)
    w = np.linalg.eigvalsh(z.T @ h @ z)
    # Zᵀ(H + sI − c AᵀA)Z = ZᵀHZ + sI: the reduced spectrum moves, H stays banded and is
    # indefinite across the constraints
    h = h + (lowest - w[0]) * np.eye(nx) - 5.0 * (a.T @ a)
    return h, a


@pytest.mark.parametrize("lowest", [-1.0, -1e-3, 1e-3, 1.0])
@pytest.mark.parametrize("nx", [40, 240, 480])
def test_certificate_never_certifies_a_saddle_and_certifies_clear_minima(rng, nx, lowest):
    h, a = _banded_problem(rng, nx, nx // 4, 3, lowest)
    dense = reduced_hessian(h, a)
    assert dense.min_eigenvalue == pytest.approx(lowest, rel=1e-6, abs=1e-9)
    certified = certify_stable(h, a)
    assert certified == (lowest > 0.0)  # sound for saddles, and found for these minima
    verdict = reduced_hessian(h, a, certify=True)
    assert verdict.stable == dense.stable
    if nx >= CERTIFY_MIN_NX and lowest > 0:
        assert np.isnan(verdict.min_eigenvalue)  # certified: the eigenvalue was not computed
    else:
        assert verdict.min_eigenvalue == pytest.approx(dense.min_eigenvalue)


def test_banded_and_dense_factorizations_agree(rng, monkeypatch):
    h, a = _banded_problem(rng, 480, 120, 3, 0.5)
    assert np.linalg.eigvalsh(h)[0] < -1.0  # only the constraints make it a minimum
    calls = []
    dpbtrf = stability.lapack.dpbtrf
    monkeypatch.setattr(
        stability.lapack, "dpbtrf", lambda *a, **k: calls.append(1) or dpbtrf(*a, **k)
    )
    banded = certify_stable(h, a)
    assert calls  # the banded factorization was the one used
    monkeypatch.setattr(stability, "SPARSE_MAX_DENSITY", -1.0)  # force the dense path
    assert certify_stable(h, a) == banded is True
    h2, a2 = _banded_problem(rng, 480, 120, 3, -0.5)
    assert certify_stable(h2, a2) is False


@pytest.mark.parametrize("nx", [40, 480])
def test_kkt_solve_matches_the_dense_solution_and_the_null_space_response(rng, nx):
    h, a = _banded_problem(rng, nx, nx // 4, 3, 0.7)
    k = np.block([[h, a.T], [a, np.zeros((a.shape[0], a.shape[0]))]])
    rhs = rng.normal(size=(k.shape[0], 3))
    solve = kkt_factor(h, a)
    assert solve is not None
    superlu = isinstance(getattr(solve, "__self__", None), scipy.sparse.linalg.SuperLU)
    assert superlu == (nx >= SPARSE_MIN_NX)
    np.testing.assert_allclose(solve(rhs), np.linalg.solve(k, rhs), rtol=1e-8, atol=1e-10)
    r = rng.normal(size=(nx, 2))
    z = null_space(a, nx)
    by_null_space = -z @ np.linalg.solve(z.T @ h @ z, z.T @ r)
    np.testing.assert_allclose(constrained_response(h, a, r), by_null_space, atol=1e-9)


@pytest.mark.parametrize("nx", [40, 480])
def test_constrained_response_refuses_a_saddle(rng, nx):
    h, a = _banded_problem(rng, nx, nx // 4, 3, -0.2)
    assert constrained_response(h, a, rng.normal(size=(nx, 1))) is None


@pytest.mark.parametrize("nx", [40, 480])
def test_singular_kkt_matrix_is_reported(rng, nx):
    h, a = _banded_problem(rng, nx, nx // 4, 3, 0.5)
    a = np.vstack([a, a[:1]])  # a repeated constraint row
    assert kkt_factor(h, a) is None


def _pattern(h, a):
    return KKTPattern(np.nonzero(h), np.nonzero(a), h.shape[0], a.shape[0])


@pytest.mark.parametrize("nx", [40, 240, 480])
def test_band_factorization_and_certificate_agree_with_the_dense_ones(rng, nx):
    h, a = _banded_problem(rng, nx, nx // 4, 3, 0.5)
    rows = np.arange(a.shape[0])
    pattern = _pattern(h, a)
    banded = pattern.plan(rows) is not None
    assert banded == (nx >= 200)  # small matrices are factorized dense
    k = np.block([[h, a.T], [a, np.zeros((a.shape[0], a.shape[0]))]])
    rhs = rng.normal(size=(k.shape[0], 2))
    solve = pattern.factor(h, a, rows)
    np.testing.assert_allclose(solve(rhs), np.linalg.solve(k, rhs), rtol=1e-8, atol=1e-10)
    half = rows[::2]  # another active set: its own layout
    k2 = np.block([[h, a[half].T], [a[half], np.zeros((half.size, half.size))]])
    np.testing.assert_allclose(
        pattern.factor(h, a, half)(rhs[: k2.shape[0]]),
        np.linalg.solve(k2, rhs[: k2.shape[0]]),
        rtol=1e-8,
        atol=1e-10,
    )
    for lowest in (0.5, -0.5, 1e-3, -1e-3):
        h2, a2 = _banded_problem(rng, nx, nx // 4, 3, lowest)
        proved = _pattern(h2, a2).certify(h2, a2, rows)
        assert proved == (certify_stable(h2, a2) if banded else None)
        assert proved is None or proved == (lowest > 0)  # never a saddle
    repeated = np.vstack([a, a[:1]])  # a repeated constraint row: singular
    assert _pattern(h, repeated).factor(h, repeated, np.arange(repeated.shape[0])) is None


def test_a_wide_band_is_left_to_the_dense_factorization(rng):
    h, a = _banded_problem(rng, 240, 60, 3, 0.5)
    h[0, :] = h[:, 0] = 1e-3  # one variable coupled to all: no narrow ordering
    h[0, 0] = 10.0
    pattern = _pattern(h, a)
    rows = np.arange(60)
    assert pattern.plan(rows) is None and pattern.certify(h, a, rows) is None
    k = np.block([[h, a.T], [a, np.zeros((60, 60))]])
    rhs = rng.normal(size=300)
    np.testing.assert_allclose(pattern.factor(h, a, rows)(rhs), np.linalg.solve(k, rhs), rtol=1e-8)


def test_long_chain_continuation_with_certificates_matches_the_dense_tests(monkeypatch):
    """40 spheres (234 variables, above CERTIFY_MIN_NX) at k3: every leg certified, then the same
    path with the certificate off; same shapes, verdicts and reported eigenvalues."""
    from magchain.models.factory import build_model
    from magchain.solve.methods import make_method

    path = uniform_path(VALIDATION, 40)
    model = build_model(path.robot, "k3")
    assert model.nx >= CERTIFY_MIN_NX
    params = [path.params(a) for a in (30.0, 45.0, 60.0)]
    verdicts = []
    certify = KKTPattern.certify  # k3 is banded: the band certificate
    monkeypatch.setattr(
        KKTPattern,
        "certify",
        lambda self, h, j, i: verdicts.append(certify(self, h, j, i)) or verdicts[-1],
    )
    fast = solve_path(make_method("newton", model), params)
    assert len(verdicts) >= 4 and all(verdicts)  # the inner legs were certified
    monkeypatch.setattr(stability, "CERTIFY_MIN_NX", 10**9)
    slow = solve_path(make_method("newton", model), params)
    for f, s in zip(fast, slow, strict=True):
        assert f.success and s.success and f.stable and s.stable
        np.testing.assert_allclose(f.positions, s.positions, atol=1e-9)
        assert np.isfinite(f.min_eigenvalue)
        assert f.min_eigenvalue == pytest.approx(s.min_eigenvalue, rel=1e-6)


def test_independent_rows_drop_duplicates_and_combinations(rng):
    """Two wall planes through one node give equal rows; a combination of rows is dependent
    too: the rows kept span the same space, and are independent."""
    a = rng.normal(size=(4, 9))
    rows = np.vstack([a, a[1], 2.0 * a[0] - a[3]])
    keep = independent_rows(rows)
    assert keep.size == 4 and np.all(np.diff(keep) > 0)
    assert np.linalg.matrix_rank(rows[keep]) == 4
    np.testing.assert_allclose(rows @ np.linalg.pinv(rows[keep]) @ rows[keep], rows, atol=1e-10)
    np.testing.assert_array_equal(independent_rows(a), np.arange(4))
    assert independent_rows(np.zeros((0, 9))).size == 0


def test_a_pattern_too_wide_for_any_ordering_skips_the_ordering(rng):
    # the lower bound of _too_wide never refuses a pattern an ordering would make narrow: on
    # random symmetric patterns, wherever it says too wide the reverse Cuthill-McKee layout is
    # too wide as well; a band scrambled by a permutation is narrow again, a full one is not
    from magchain.solve import kkt

    n = 240
    limit = kkt._BAND_MAX_WIDTH * n
    for width in (2, 6, 14, 30, 60, 120):
        for _ in range(3):
            i, j = np.nonzero(np.abs(np.subtract.outer(np.arange(n), np.arange(n))) <= width)
            keep = rng.random(i.size) < 0.7
            perm = rng.permutation(n)
            rows, cols = perm[i[keep]], perm[j[keep]]
            rows, cols = np.r_[rows, cols], np.r_[cols, rows]
            _, inv = kkt._ordering(rows, cols, n)
            rcm = int(np.max(np.abs(inv[rows] - inv[cols]), initial=0))
            if kkt._too_wide(rows, cols, n):
                assert rcm > limit
            if width <= 6:
                assert not kkt._too_wide(rows, cols, n)
    full_i, full_j = np.nonzero(np.ones((n, n)))
    assert kkt._too_wide(full_i, full_j, n)
