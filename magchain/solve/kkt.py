"""Linear algebra on the KKT matrix of an equilibrium's active constraints.

At a KKT point with Hessian of the Lagrangian H (nx, nx) and active constraint rows A (na, nx),
the matrix [[H, Aᵀ], [A, 0]] is what Newton's method on the equilibrium solves with
(:mod:`magchain.solve.newton`) and what the linear response of the equilibrium to a small extra
load r is made of:

    δx = −Z (Zᵀ H Z)⁻¹ Zᵀ r  =  the x-part of the solution of [[H, Aᵀ], [A, 0]] [δx; μ] = [−r; 0],

Z a basis of the null space of A (the two are equal when A has full row rank and Zᵀ H Z is
nonsingular). The left side costs a null space and a product of nx × nx matrices, the right
one a factorization of a matrix that is sparse for the ``kN`` rungs of long chains; both are
here.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.linalg
import scipy.sparse
import scipy.sparse.linalg
from numpy.typing import NDArray
from scipy.linalg import lapack

from .stability import certify_stable, null_space, sparse_hessian

__all__ = [
    "constrained_response",
    "dense_kkt_factor",
    "independent_rows",
    "kkt_factor",
    "null_space_response",
]


def _singular(pivots: NDArray[np.float64]) -> bool:
    """Whether the pivots of an LU factorization say the matrix is numerically singular."""
    d = np.abs(pivots)
    return not np.all(np.isfinite(d)) or d.min() <= 1e-13 * max(d.max(), 1.0)


RANK_RTOL = 1e-10
"""A row whose part outside the span of the rows kept before it is below this fraction of the
largest row is linearly dependent on them (:func:`independent_rows`)."""


def independent_rows(a: NDArray[np.float64]) -> NDArray[np.intp]:
    """Indices (ascending) of a largest set of linearly independent rows of ``a`` (na, nx), by
    a QR factorization of aᵀ with column pivoting; the rows left out are combinations of the
    rows kept (to :data:`RANK_RTOL`). Two wall planes through one node (the floor of two
    segments of a bend, both active in the piece that holds the corner) are such a pair."""
    if a.shape[0] == 0:
        return np.arange(0)
    r, piv = scipy.linalg.qr(a.T, mode="r", pivoting=True)
    d = np.abs(np.diag(r))
    rank = int(np.count_nonzero(d > RANK_RTOL * max(float(d[0]), 1e-300)))
    return np.sort(piv[:rank])


def kkt_factor(
    hess: NDArray[np.float64], a: NDArray[np.float64]
) -> Callable[[NDArray[np.float64]], NDArray[np.float64]] | None:
    """A solver of the KKT system [[H, Aᵀ], [A, 0]] (``hess`` (nx, nx), active rows ``a``
    (na, nx)), or None when the matrix is numerically singular.

    Dense LU (LAPACK, :func:`dense_kkt_factor`), or SuperLU when the Hessian is large and
    sparse (:func:`magchain.solve.stability.sparse_hessian`): for a ``k3`` chain of 100 spheres,
    594 variables and 198 active rows with 3.8 % of the Hessian nonzero, SuperLU factors it
    several times faster than the dense LU (``bench/kkt.md``, from ``scripts/bench_kkt.py``).
    """
    if sparse_hessian(hess):
        h = scipy.sparse.csc_array(hess)
        rows = scipy.sparse.csc_array(a)
        k_s = scipy.sparse.block_array([[h, rows.T], [rows, None]], format="csc")
        try:
            lu_s = scipy.sparse.linalg.splu(k_s)
        except RuntimeError:  # "Factor is exactly singular"
            return None
        return None if _singular(lu_s.U.diagonal()) else lu_s.solve
    return dense_kkt_factor(hess, a)


def dense_kkt_factor(
    hess: NDArray[np.float64], a: NDArray[np.float64]
) -> Callable[[NDArray[np.float64]], NDArray[np.float64]] | None:
    """:func:`kkt_factor` by dense LU (LAPACK), whatever the sparsity."""
    nx, na = hess.shape[0], a.shape[0]
    k = np.zeros((nx + na, nx + na), order="F")
    k[:nx, :nx] = hess
    k[:nx, nx:] = a.T
    k[nx:, :nx] = a
    lu, piv, info = lapack.dgetrf(k, overwrite_a=1)
    if info != 0 or _singular(np.diag(lu)):
        return None

    def solve(rhs: NDArray[np.float64]) -> NDArray[np.float64]:
        return lapack.dgetrs(lu, piv, rhs)[0]

    return solve


def constrained_response(
    hess: NDArray[np.float64], a: NDArray[np.float64], r: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """δx = −Z (Zᵀ H Z)⁻¹ Zᵀ r for each column of ``r`` (nx, k): the first-order move of the
    equilibrium under the extra load gradient r, constrained to the rows ``a`` (na, nx); None
    when Zᵀ H Z (``hess`` reduced to the null space of ``a``) is not positive definite.

    Long chains with a sparse Hessian (those :func:`kkt_factor` factors sparse) solve the KKT
    system once the certificate of :func:`magchain.solve.stability.certify_stable` holds; the
    others, and those the certificate or the factorization fails on, take the null-space route.
    """
    nx = hess.shape[0]
    h = 0.5 * (hess + hess.T)
    if sparse_hessian(h) and certify_stable(h, a):
        solve = kkt_factor(h, a)
        if solve is not None:
            rhs = np.zeros((nx + a.shape[0], r.shape[1]))
            rhs[:nx] = -r
            out = solve(rhs)[:nx]
            if np.all(np.isfinite(out)):
                return out
    return null_space_response(h, a, r)


def null_space_response(
    hess: NDArray[np.float64], a: NDArray[np.float64], r: NDArray[np.float64]
) -> NDArray[np.float64] | None:
    """:func:`constrained_response` by the null-space route, whatever the size: a basis Z, the
    Cholesky factorization of Zᵀ H Z (None when it fails) and two products."""
    nx = hess.shape[0]
    z = null_space(a, nx) if a.shape[0] else np.eye(nx)
    if z.shape[1] == 0:
        return np.zeros_like(r)
    try:
        chol = scipy.linalg.cho_factor(z.T @ (0.5 * (hess + hess.T)) @ z)
    except scipy.linalg.LinAlgError:
        return None
    return -z @ scipy.linalg.cho_solve(chol, z.T @ r)
