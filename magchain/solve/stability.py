"""Second-order test of a stationary point: is it a minimum or a saddle?

IPOPT returns a KKT point. It is a strict local minimum when the Hessian of the Lagrangian,
reduced to the null space of the active constraints' Jacobian, is positive definite.

The null space comes from a complete QR factorization of the active Jacobian's transpose (the
columns of Q beyond its rank), with an SVD only when the active rows are rank deficient; only the
smallest eigenpair of the reduced Hessian is computed. Both are dense problems, done in LAPACK
without the thread pool of a large BLAS call.

A certificate instead of the eigenvalue
---------------------------------------
For long chains the null space and the reduced Hessian cost O(nx³) with a large constant (90 %
of a continuation leg of 100 spheres). Where only the verdict is needed (an inner leg of a
continuation step), :func:`certify_stable` tries a cheaper sufficient test: if the Cholesky
factorization of

    M = H + ρ AᵀA − τ I

succeeds, then zᵀHz = zᵀMz + τ|z|² > τ|z|² for every z with Az = 0, so the smallest eigenvalue of
the reduced Hessian (orthonormal basis) exceeds τ > ``STABLE_EIGENVALUE``: the point is a strict
minimum. (Conversely, for a strict minimum M is positive definite for every ρ large enough:
Finsler's lemma; two values of ρ are tried.) One Cholesky factorization of an nx × nx matrix
replaces a QR, two products and an eigensolver (a banded one, after a bandwidth-reducing
ordering, for the ``kN`` rungs); when it fails, which is no proof of anything,
the full test runs. A certified verdict has ``min_eigenvalue`` NaN (not computed).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from . import lapack

if TYPE_CHECKING:
    import scipy.sparse

__all__ = [
    "CERTIFY_MIN_NX",
    "CERTIFY_PENALTIES",
    "SPARSE_MAX_DENSITY",
    "SPARSE_MIN_NX",
    "StabilityVerdict",
    "active_set",
    "certificate_shift",
    "certify_stable",
    "hessian_scale",
    "null_space",
    "penalty_scales",
    "reduced_hessian",
    "reduced_hessian_test",
    "sparse_hessian",
]

ACTIVE_MULTIPLIER = 1e-8
"""An inequality whose multiplier exceeds this (in E0 units), and its gap, is active."""
ACTIVE_GAP = 1e-7
"""An inequality within this of its bound is active."""
STABLE_EIGENVALUE = 1e-9
"""Smallest reduced-Hessian eigenvalue (E0 per scaled variable²) that counts as positive."""
_RANK_TOL = 1e-10
"""Relative size of a diagonal entry of R below which the active rows count as dependent."""
CERTIFY_MIN_NX = 200
"""Fewest variables for which :func:`certify_stable` is tried before the full test. Below it
the full test is cheap (0.66 ms at 144 variables, 0.96 ms at 174, ``bench/kkt.md``) and the
certificate, at 58–67 % of it, saves less than the full test that still runs on each step's
result costs; at 294 variables it takes 1.2–1.3 ms against 3.6 ms."""
SPARSE_MIN_NX = 400
"""Fewest variables for which a sparse Hessian is worth sparse linear algebra: the certificate's
banded factorization here, the KKT factorization of :mod:`magchain.solve.kkt`. At 294
variables (50 spheres, ``k8``) SuperLU took 3.7 ms against 2.3 ms for the dense LU when this
was chosen; at 594 the sparse routes are 1.6–8× faster (``bench/kkt.md``)."""
SPARSE_MAX_DENSITY = 0.25
"""Largest fraction of nonzero Hessian entries that counts as sparse (the ``kN`` rungs of long
chains: a banded Hessian)."""
CERTIFY_MARGIN = 1e-11
"""τ of the certificate relative to the largest diagonal entry of M (beyond the rounding error
of a Cholesky factorization of a few hundred rows), and at least 10 ``STABLE_EIGENVALUE``."""


@dataclass(frozen=True)
class StabilityVerdict:
    """Outcome of the second-order test.

    Attributes
    ----------
    stable : bool
        Smallest eigenvalue > ``STABLE_EIGENVALUE``.
    min_eigenvalue : float
        Smallest eigenvalue of the reduced Hessian (E0 per scaled variable²).
    direction : ndarray, shape (nx,)
        Its eigenvector mapped back to the decision variables (unit norm): the direction of
        most negative curvature along the constraints. NaN and zeros for a verdict of
        :func:`certify_stable` (stable, eigenvalue not computed).
    active : ndarray of bool, shape (ng,)
        Which constraints were taken as active.
    """

    stable: bool
    min_eigenvalue: float
    direction: NDArray[np.float64]
    active: NDArray[np.bool_]


def active_set(
    g: NDArray[np.float64], lbg: NDArray[np.float64], lam_g: NDArray[np.float64], n_eq: int
) -> NDArray[np.bool_]:
    """Which constraints are active: every equality, and each inequality ``g >= lbg`` whose
    gap is below ``ACTIVE_GAP``, or whose multiplier exceeds both ``ACTIVE_MULTIPLIER`` and
    its gap.

    The second test tells a contact from what an interior-point solve leaves on an open one:
    there |λ|·gap ≈ μ, its barrier parameter, on every inequality, and |λ| ≥ gap is
    gap ≤ √μ. A multiplier alone would take for contacts the open pairs whose gap is below
    μ/``ACTIVE_MULTIPLIER`` (gaps up to 1e-3 after the 100-sphere cold solve of
    ``bench/cost_scaling.md``, which ended with |λ|·gap ≈ 9e-12 on every pair), and Newton's
    method would then close them.

    Parameters
    ----------
    g, lbg, lam_g : ndarray, shape (ng,)
        Constraint values, lower bounds and multipliers (equalities first).
    n_eq : int
        Number of equalities.
    """
    active = np.ones(g.shape[0], dtype=bool)
    ineq = slice(n_eq, None)
    gap = g[ineq] - lbg[ineq]
    lam = np.abs(lam_g[ineq])
    active[ineq] = (gap < ACTIVE_GAP) | ((lam > ACTIVE_MULTIPLIER) & (lam >= gap))
    return active


def null_space(a: NDArray[np.float64], nx: int) -> NDArray[np.float64]:
    """An orthonormal basis (nx, nx − rank) of the null space of the rows ``a`` (na, nx)."""
    na = a.shape[0]
    if na == 0:
        return np.eye(nx)
    if na >= nx:
        return _svd_null_space(a)
    qr, tau, _, info = lapack.dgeqrf(a.T)
    diag = np.abs(np.diag(qr))
    if info != 0 or not diag.min() > _RANK_TOL * max(diag.max(), 1.0):
        return _svd_null_space(a)
    full = np.zeros((nx, nx), order="F")
    full[:, :na] = qr
    q, _, info = lapack.dorgqr(full, tau, overwrite_a=1)
    if info != 0:
        return _svd_null_space(a)
    return q[:, na:]


def _svd_null_space(a: NDArray[np.float64]) -> NDArray[np.float64]:
    """The null space of ``a`` by SciPy's SVD, where the QR route does not apply."""
    import scipy.linalg  # rank-deficient rows only

    return scipy.linalg.null_space(a)


def _positive_definite(m: scipy.sparse.csr_array) -> bool:
    """Whether the Cholesky factorization of the sparse symmetric ``m`` succeeds: banded, after
    a reverse Cuthill–McKee ordering, when that makes it narrow (``kN`` rungs of long chains),
    else dense."""
    nx = m.shape[0]
    from scipy.sparse.csgraph import reverse_cuthill_mckee  # long sparse models only

    perm = reverse_cuthill_mckee(m, symmetric_mode=True)
    coo = m[perm][:, perm].tocoo()
    upper = coo.row <= coo.col
    rows, cols, vals = coo.row[upper], coo.col[upper], coo.data[upper]
    width = int(np.max(cols - rows, initial=0))
    if width <= nx // 8:
        ab = np.zeros((width + 1, nx), order="F")
        ab[width + rows - cols, cols] = vals
        _, info = lapack.dpbtrf(ab, lower=0, overwrite_ab=1)
        return info == 0
    _, info = lapack.dpotrf(m.toarray(), lower=0, clean=0, overwrite_a=1)
    return info == 0


def sparse_hessian(hess: NDArray[np.float64]) -> bool:
    """Whether ``hess`` is large and sparse enough for sparse linear algebra
    (``SPARSE_MIN_NX``, ``SPARSE_MAX_DENSITY``)."""
    nx = hess.shape[0]
    return nx >= SPARSE_MIN_NX and np.count_nonzero(hess) <= SPARSE_MAX_DENSITY * nx * nx


def hessian_scale(hess: NDArray[np.float64]) -> float:
    """The Hessian's scale: its largest diagonal entry in magnitude, at least 1."""
    return max(float(np.abs(np.diagonal(hess)).max()), 1.0)


def penalty_scales(hess: NDArray[np.float64], a: NDArray[np.float64]) -> tuple[float, float] | None:
    """What ρ in H + ρAᵀA is measured in (``hess`` (nx, nx), rows ``a`` (na, nx)): the
    Hessian's scale (:func:`hessian_scale`) and the smallest squared row norm of ``a`` (1
    without rows); ρ = c · scale / row² dominates H across the rows from c of about 10. None
    when a row is zero."""
    row_sq = float(np.einsum("ij,ij->i", a, a).min()) if a.shape[0] else 1.0
    scale = hessian_scale(hess)
    return (scale, row_sq) if row_sq > 0.0 else None


CERTIFY_PENALTIES = (10.0, 1000.0)
"""The certificate's penalties ρ = c · scale / row² (:func:`penalty_scales`), for these c in
turn."""


def certificate_shift(diag_max: float) -> float:
    """τ, subtracted from the diagonal of H + ρAᵀA (largest diagonal entry ``diag_max``) before
    its Cholesky factorization: the certificate proves the smallest eigenvalue above it."""
    return max(10.0 * STABLE_EIGENVALUE, CERTIFY_MARGIN * diag_max)


def certify_stable(hess: NDArray[np.float64], a: NDArray[np.float64]) -> bool:
    """True when the Cholesky certificate (module doc) proves the reduced Hessian of ``hess``
    (nx, nx) on the null space of the rows ``a`` (na, nx) positive definite; False proves
    nothing."""
    nx = hess.shape[0]
    if not np.all(np.isfinite(hess)):
        return False
    scales = penalty_scales(hess, a)
    if scales is None:
        return False
    scale, row_sq = scales
    sparse = sparse_hessian(hess)
    if sparse:
        import scipy.sparse  # where a sparse Hessian asks for it (0.3 s to import)

        rows = scipy.sparse.csr_array(a)
        ata = rows.T @ rows if a.shape[0] else scipy.sparse.csr_array((nx, nx))
        h = scipy.sparse.csr_array(hess)
        h = 0.5 * (h + h.T)
        eye = scipy.sparse.eye_array(nx, format="csr")
    else:  # a dense Hessian (all pairs): AᵀA dense too
        h = 0.5 * (hess + hess.T)
        ata = a.T @ a
    for c in CERTIFY_PENALTIES:
        m = h + (c * scale / row_sq) * ata
        tau = certificate_shift(float(np.max(m.diagonal())))
        if sparse:
            ok = _positive_definite((m - tau * eye).tocsr())
        else:
            m[np.diag_indices(nx)] -= tau
            ok = lapack.dpotrf(m, lower=0, clean=0, overwrite_a=1)[1] == 0
        if ok:
            return True
    return False


def _full_test(
    hess: NDArray[np.float64], a: NDArray[np.float64]
) -> tuple[float, NDArray[np.float64]]:
    """The smallest eigenvalue of the reduced Hessian of ``hess`` on the null space of the rows
    ``a``, and the direction of its eigenvector (unit norm; ∞ and zeros without a null
    space)."""
    nx = hess.shape[0]
    z = null_space(a, nx)
    if z.shape[1] == 0:
        return np.inf, np.zeros(nx)
    hz = z.T @ (0.5 * (hess + hess.T)) @ z
    w, v = _lowest_eigenpair(np.asfortranarray(hz))
    direction = z @ v
    direction /= np.linalg.norm(direction)
    return w, direction


def _lowest_eigenpair(h: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    w, v, _, _, info = lapack.dsyevr(h, compute_v=1, range="I", il=1, iu=1, overwrite_a=1)
    if info != 0:
        w_all, v_all = np.linalg.eigh(h)
        return float(w_all[0]), v_all[:, 0]
    return float(w[0]), v[:, 0]


def reduced_hessian(
    hess: NDArray[np.float64],
    a: NDArray[np.float64],
    symmetry: NDArray[np.float64] | None = None,
    active: NDArray[np.bool_] | None = None,
    certify: bool = False,
    band: Callable[[], bool | None] | None = None,
    kernel: Any = None,
) -> StabilityVerdict:
    """Second-order test given the active constraint rows directly.

    Parameters
    ----------
    hess : ndarray, shape (nx, nx)
        Hessian of the Lagrangian with respect to x.
    a : ndarray, shape (na, nx)
        Jacobian rows of the active constraints.
    symmetry : ndarray, shape (nx,) or None
        Generator of a continuous symmetry at x, removed from the test space (see
        :func:`reduced_hessian_test`).
    active : ndarray of bool or None
        Stored in the verdict as is.
    certify : bool
        Only the verdict is needed: try :func:`certify_stable` first from ``CERTIFY_MIN_NX``
        variables (module doc).
    band : callable or None
        The same certificate of these rows by a band factorization
        (:meth:`magchain.solve.kkt.KKTPattern.certify`): True or False as
        :func:`certify_stable`, None where the band is not narrow. Tried instead of the dense
        one when there is no symmetry row; when it fails, the dense one would too, and the full
        test runs.
    kernel : SecondOrderKernel or None
        The full test compiled (:class:`~magchain.solve.second_order.SecondOrderKernel`), the
        same eigenvalue and direction bit for bit; its first test is checked against the
        Python one, and where it refuses or has disagreed the Python test runs.
    """
    nx = hess.shape[0]
    norm = 0.0 if symmetry is None else float(np.linalg.norm(symmetry))
    with_symmetry = norm > 1e-9
    if with_symmetry:
        a = np.vstack([a, symmetry / norm])
    act = np.zeros(0, dtype=bool) if active is None else active
    if certify and nx >= CERTIFY_MIN_NX:
        proved = None if band is None or with_symmetry else band()
        if proved is None:
            proved = certify_stable(hess, a)
        if proved:
            return StabilityVerdict(True, float("nan"), np.zeros(nx), act)
    if kernel is None:
        w, direction = _full_test(hess, a)
    else:  # the compiled test, checked against the Python one at its first call
        w, direction = kernel.checked(
            lambda: kernel(hess, a, _RANK_TOL), lambda: _full_test(hess, a)
        )
    return StabilityVerdict(bool(w > STABLE_EIGENVALUE), w, direction, act)


def reduced_hessian_test(
    hess: NDArray[np.float64],
    jac: NDArray[np.float64],
    g: NDArray[np.float64],
    lbg: NDArray[np.float64],
    lam_g: NDArray[np.float64],
    n_eq: int,
    symmetry: NDArray[np.float64] | None = None,
    certify: bool = False,
) -> StabilityVerdict:
    """Reduced-Hessian test at a KKT point.

    Parameters
    ----------
    hess : ndarray, shape (nx, nx)
        Hessian of the Lagrangian f + λᵀg with respect to x.
    jac : ndarray, shape (ng, nx)
        Constraint Jacobian.
    g, lbg, lam_g : ndarray, shape (ng,)
        Constraint values, lower bounds and multipliers; the first ``n_eq`` are equalities,
        the others ``g >= lbg``.
    symmetry : ndarray, shape (nx,) or None
        Generator of a continuous symmetry of the problem at x (a rotation of the whole robot
        about an axis of symmetry of its loads). Moving along it changes no energy, so it is
        removed from the test space: the equilibrium is judged modulo the symmetry.
    certify : bool
        Only the verdict is needed (:func:`reduced_hessian`).
    """
    active = active_set(g, lbg, lam_g, n_eq)
    return reduced_hessian(hess, jac[active], symmetry, active, certify)
