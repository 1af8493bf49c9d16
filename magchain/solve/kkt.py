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

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import lapack
from .stability import (
    CERTIFY_PENALTIES,
    certificate_shift,
    certify_stable,
    hessian_scale,
    null_space,
    sparse_hessian,
)

__all__ = [
    "BAND_MIN_SIZE",
    "DenseLU",
    "KKTPattern",
    "always_dense",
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
    import scipy.linalg  # walls' rows only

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
        import scipy.sparse  # long sparse models only
        from scipy.sparse.linalg import splu  # 15 ms to import

        h = scipy.sparse.csc_array(hess)
        rows = scipy.sparse.csc_array(a)
        k_s = scipy.sparse.block_array([[h, rows.T], [rows, None]], format="csc")
        try:
            lu_s = splu(k_s)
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
    return DenseLU(lu, piv)


class DenseLU:
    """A dense LU factorization (LAPACK's dgetrf): called with a right side, the solution.

    Attributes
    ----------
    lu : ndarray, shape (n, n), Fortran order
        The factors.
    piv : ndarray of int32, shape (n,)
        The pivots, 0-based (SciPy's convention).
    """

    __slots__ = ("lu", "piv")

    def __init__(self, lu: NDArray[np.float64], piv: NDArray[np.int32]) -> None:
        self.lu, self.piv = lu, piv

    def __call__(self, rhs: NDArray[np.float64]) -> NDArray[np.float64]:
        return lapack.dgetrs(self.lu, self.piv, rhs)[0]


BAND_MIN_SIZE = 200
"""Smallest KKT matrix (rows) factorized in band form when its ordering makes it narrow; a
smaller one is factorized dense (0.26 ms at 192 rows, ``bench/kkt.md``)."""


def always_dense(nx: int, ng: int) -> bool:
    """Whether every KKT matrix of a model of ``nx`` variables and ``ng`` constraints is
    factorized dense: even with every row active it is smaller than :data:`BAND_MIN_SIZE`."""
    return nx + ng < BAND_MIN_SIZE


_BAND_MAX_WIDTH = 1.0 / 8.0
"""Widest band, as a fraction of the rows, that is factorized in band form."""
_MAX_PLANS = 64
"""Active sets whose band layout a :class:`KKTPattern` keeps (the oldest dropped beyond)."""


class KKTPattern:
    """The KKT matrices [[H, A_Iᵀ], [A_I, 0]] of one model, factorized in band form where a
    reverse Cuthill–McKee ordering of their structure makes them narrow.

    A discretized rod, or a chain with neighbour truncation, couples each variable to a few
    neighbours only; ordered so that these sit next to each other, its KKT matrix of a few
    hundred rows is a band of width about ten, and LAPACK's band LU (partial pivoting within
    the band) costs a small fraction of the dense LU. The ordering and the places of the
    entries depend only on the structural sparsity of H and A and on the active rows I, so
    they are computed once per active set; each factorization gathers the band from the dense
    matrices, with no sparse-matrix construction on the way. A matrix whose band is wide (the
    all-pairs chain) goes to :func:`kkt_factor`.

    Parameters
    ----------
    hess_pattern, jac_pattern : tuple of int arrays
        (rows, columns) of the structural nonzeros of H (nx, nx) and of the Jacobian A (ng, nx).
    nx, ng : int
        Variables and constraints.
    """

    def __init__(
        self,
        hess_pattern: tuple[NDArray[np.intp], NDArray[np.intp]],
        jac_pattern: tuple[NDArray[np.intp], NDArray[np.intp]],
        nx: int,
        ng: int,
    ) -> None:
        self.nx, self.ng = int(nx), int(ng)
        self._hr, self._hc = (np.asarray(v, dtype=np.intp) for v in hess_pattern)
        self._jr, self._jc = (np.asarray(v, dtype=np.intp) for v in jac_pattern)
        self._plans: dict[tuple[str, bytes], Any] = {}
        self._lock = threading.Lock()
        # no active set makes a KKT matrix (nx + its rows) or the certificate's (nx) large
        # enough for the band: dense at once, without looking up a layout per call
        self._dense_kkt = always_dense(self.nx, self.ng)
        self._dense_certificate = self.nx < BAND_MIN_SIZE

    def _cached(self, kind: str, idx: NDArray[np.intp], make: Callable[[NDArray[np.intp]], Any]):
        idx = np.asarray(idx, dtype=np.intp)
        key = (kind, idx.tobytes())
        with self._lock:  # one pattern may serve solves in several threads
            if key in self._plans:
                return self._plans[key]
        value = make(idx)
        with self._lock:
            if len(self._plans) >= _MAX_PLANS:
                self._plans.pop(next(iter(self._plans)))
            return self._plans.setdefault(key, value)

    def _active_entries(
        self, idx: NDArray[np.intp]
    ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
        """The Jacobian's structural entries in the active rows ``idx``: their indices in the
        pattern, their row among the active rows and their column."""
        pos = np.full(self.ng, -1, dtype=np.intp)
        pos[idx] = np.arange(idx.size)
        keep = np.flatnonzero(pos[self._jr] >= 0)
        return keep, pos[self._jr[keep]], self._jc[keep]

    def plan(self, idx: NDArray[np.intp]) -> _BandPlan | None:
        """The band layout of the KKT matrix of active rows ``idx`` (None: not narrow)."""
        return self._cached("kkt", idx, self._layout)

    def _layout(self, idx: NDArray[np.intp]) -> _BandPlan | None:
        nx, na = self.nx, idx.size
        n = nx + na
        if n < BAND_MIN_SIZE:
            return None
        keep, a_row, ac = self._active_entries(idx)
        ar = a_row + nx
        rows = np.concatenate([self._hr, ar, ac])
        cols = np.concatenate([self._hc, ac, ar])
        if _too_wide(rows, cols, n):
            return None
        perm, inv = _ordering(rows, cols, n)
        pr, pc = inv[rows], inv[cols]
        kl, ku = int(np.max(pr - pc, initial=0)), int(np.max(pc - pr, initial=0))
        if max(kl, ku) > _BAND_MAX_WIDTH * n:
            return None
        # where each entry goes in LAPACK's band storage (ab[kl + ku + i - j, j] = K[i, j]) and
        # where its value comes from in the dense H and Jacobian
        jac_flat = self._jr[keep] * nx + ac
        return _BandPlan(
            n=n,
            kl=kl,
            ku=ku,
            perm=perm,
            dest=(kl + ku + pr - pc, pc),
            hess_flat=self._hr * nx + self._hc,
            jac_flat=jac_flat,
        )

    def _certificate_layout(self, idx: NDArray[np.intp]) -> _CertificatePlan | None:
        nx, na = self.nx, idx.size
        if nx < BAND_MIN_SIZE:
            return None
        keep, a_row, a_col = self._active_entries(idx)
        # the entries of AᵀA: every pair of entries in one row of A
        order = np.argsort(a_row, kind="stable")
        starts = np.searchsorted(a_row[order], np.arange(na + 1))
        e1, e2 = [], []
        for r in range(na):
            ents = order[starts[r] : starts[r + 1]]
            e1.append(np.repeat(ents, ents.size))
            e2.append(np.tile(ents, ents.size))
        e1 = np.concatenate(e1) if e1 else np.zeros(0, dtype=np.intp)
        e2 = np.concatenate(e2) if e2 else np.zeros(0, dtype=np.intp)
        rows = np.concatenate([self._hr, a_col[e1], np.arange(nx)])
        cols = np.concatenate([self._hc, a_col[e2], np.arange(nx)])
        if _too_wide(rows, cols, nx):
            return None
        _, inv = _ordering(rows, cols, nx)
        pr, pc = inv[rows], inv[cols]
        width = int(np.max(np.abs(pr - pc), initial=0))
        if width > _BAND_MAX_WIDTH * nx:
            return None

        def upper(i: NDArray[np.intp], j: NDArray[np.intp]) -> tuple[NDArray, NDArray]:
            """Entries (i, j) of the ordered matrix on or above the diagonal, and their place
            in the flattened upper band storage (ab[width + i - j, j], column-major)."""
            up = np.flatnonzero(i <= j)
            return up, j[up] * (width + 1) + width + i[up] - j[up]

        h_up, h_dest = upper(inv[self._hr], inv[self._hc])
        p_up, p_dest = upper(inv[a_col[e1]], inv[a_col[e2]])
        return _CertificatePlan(
            nx=nx,
            width=width,
            rows=na,
            h_flat=(self._hr * nx + self._hc)[h_up],
            h_flat_t=(self._hc * nx + self._hr)[h_up],
            h_dest=h_dest,
            a_flat=self._jr[keep] * nx + a_col,
            a_row=a_row,
            e1=e1[p_up],
            e2=e2[p_up],
            p_dest=p_dest,
        )

    def certify(
        self, hess: NDArray[np.float64], jac: NDArray[np.float64], idx: NDArray[np.intp]
    ) -> bool | None:
        """:func:`~magchain.solve.stability.certify_stable` of ``hess`` on the rows ``idx`` of
        ``jac`` by a band Cholesky factorization in the ordering of its structure: True proves
        the point a strict minimum, False proves nothing; None when the band is not narrow
        (use the dense certificate)."""
        if self._dense_certificate:
            return None
        plan = self._cached("certificate", idx, self._certificate_layout)
        if plan is None:
            return None
        return plan.certify(hess, jac)

    def factor(
        self, hess: NDArray[np.float64], jac: NDArray[np.float64], idx: NDArray[np.intp]
    ) -> Callable[[NDArray[np.float64]], NDArray[np.float64]] | None:
        """A solver of the KKT system of ``hess`` (nx, nx) and the rows ``idx`` of ``jac``
        (ng, nx), or None when it is numerically singular (band LU where narrow, else
        :func:`kkt_factor`), or has more rows than variables (then singular whatever its
        entries: not factored, nor laid out)."""
        if idx.size > self.nx:
            return None
        plan = None if self._dense_kkt else self.plan(idx)
        if plan is None:
            return kkt_factor(hess, jac[idx])
        return plan.factor(hess, jac)


@dataclass(frozen=True)
class _BandPlan:
    """Band layout of one KKT matrix (:class:`KKTPattern`): its size, the band's widths below
    and above the diagonal, the ordering, where each entry goes in the band storage, and where
    its value is in the flattened H and Jacobian (the Jacobian's entries twice: A and Aᵀ)."""

    n: int
    kl: int
    ku: int
    perm: NDArray[np.intp]
    dest: tuple[NDArray[np.intp], NDArray[np.intp]]
    hess_flat: NDArray[np.intp]
    jac_flat: NDArray[np.intp]

    def factor(
        self, hess: NDArray[np.float64], jac: NDArray[np.float64]
    ) -> Callable[[NDArray[np.float64]], NDArray[np.float64]] | None:
        kl, ku, perm = self.kl, self.ku, self.perm
        a_vals = np.take(jac, self.jac_flat)
        vals = np.concatenate([np.take(hess, self.hess_flat), a_vals, a_vals])
        ab = np.zeros((2 * kl + ku + 1, self.n), order="F")
        ab[self.dest] = vals
        lu, piv, info = lapack.dgbtrf(ab, kl, ku, overwrite_ab=1)
        if info != 0 or _singular(lu[kl + ku]):
            return None

        def solve(rhs: NDArray[np.float64]) -> NDArray[np.float64]:
            out = np.empty_like(rhs, dtype=float)
            out[perm] = lapack.dgbtrs(lu, kl, ku, rhs[perm], piv)[0]
            return out

        return solve


@dataclass(frozen=True)
class _CertificatePlan:
    """Band layout of the certificate's matrix H + ρAᵀA − τI (:meth:`KKTPattern.certify`):
    where the upper triangle's entries of H (and of Hᵀ, averaged) and of AᵀA (the products of
    entries e1, e2 of A) go in the flattened band storage, and where A's entries and rows are."""

    nx: int
    width: int
    rows: int
    h_flat: NDArray[np.intp]
    h_flat_t: NDArray[np.intp]
    h_dest: NDArray[np.intp]
    a_flat: NDArray[np.intp]
    a_row: NDArray[np.intp]
    e1: NDArray[np.intp]
    e2: NDArray[np.intp]
    p_dest: NDArray[np.intp]

    def certify(self, hess: NDArray[np.float64], jac: NDArray[np.float64]) -> bool:
        if not np.all(np.isfinite(hess)):
            return False
        a = np.take(jac, self.a_flat)
        row_sq = np.bincount(self.a_row, a * a, minlength=self.rows)
        row_min = float(row_sq.min()) if self.rows else 1.0
        if not row_min > 0.0:
            return False
        scale = hessian_scale(hess)
        size = (self.width + 1) * self.nx
        h = 0.5 * (np.take(hess, self.h_flat) + np.take(hess, self.h_flat_t))
        h_band = np.bincount(self.h_dest, h, minlength=size)
        p_band = np.bincount(self.p_dest, a[self.e1] * a[self.e2], minlength=size)
        for c in CERTIFY_PENALTIES:
            ab = (h_band + (c * scale / row_min) * p_band).reshape(
                (self.width + 1, self.nx), order="F"
            )
            diag = ab[self.width]
            diag -= certificate_shift(float(np.max(diag)))
            if lapack.dpbtrf(ab, lower=0, overwrite_ab=1)[1] == 0:
                return True
        return False


def _too_wide(rows: NDArray[np.intp], cols: NDArray[np.intp], n: int) -> bool:
    """Whether every ordering of the pattern (``rows``, ``cols``) of an n × n matrix leaves it
    wider than the widest band factorized (:data:`_BAND_MAX_WIDTH`), so that no ordering
    need be computed: a row with d distinct columns (its own place counted) reaches at least
    (d − 1)/2 places from the diagonal on one side in any ordering. An all-pairs chain's
    Hessian has full rows; its reverse Cuthill–McKee ordering (SciPy's sparse graphs, 0.4 s
    to import) would only have found it too wide."""
    seen = np.zeros(n * n, dtype=bool)
    seen[rows * n + cols] = True
    seen[np.arange(n) * (n + 1)] = True
    widest = int(np.max(np.count_nonzero(seen.reshape(n, n), axis=1), initial=0))
    return (widest - 1) / 2 > _BAND_MAX_WIDTH * n


def _ordering(
    rows: NDArray[np.intp], cols: NDArray[np.intp], n: int
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The reverse Cuthill–McKee ordering of the symmetrized pattern (``rows``, ``cols``) of an
    n × n matrix, and its inverse (the new place of each row)."""
    import scipy.sparse

    pattern = scipy.sparse.csr_array((np.ones(rows.size), (rows, cols)), shape=(n, n))
    from scipy.sparse.csgraph import reverse_cuthill_mckee  # only where a band may pay

    perm = reverse_cuthill_mckee(pattern + pattern.T, symmetric_mode=True)
    inv = np.empty(n, dtype=np.intp)
    inv[perm] = np.arange(n)
    return perm, inv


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
    reduced = z.T @ (0.5 * (hess + hess.T)) @ z
    if not np.all(np.isfinite(reduced)):
        return None
    # what scipy.linalg.cho_factor and cho_solve call, with their arguments
    chol, info = lapack.dpotrf(reduced, lower=0, clean=0)
    if info != 0:
        return None
    return -z @ lapack.dpotrs(chol, z.T @ r, lower=0)[0]
