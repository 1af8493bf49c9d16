"""Second-order test of a stationary point: is it a minimum or a saddle?

IPOPT returns a KKT point. It is a strict local minimum when the Hessian of the Lagrangian,
reduced to the null space of the active constraints' Jacobian, is positive definite.

The null space comes from a complete QR factorization of the active Jacobian's transpose (the
columns of Q beyond its rank), with an SVD only when the active rows are rank deficient; only the
smallest eigenpair of the reduced Hessian is computed. Both are small dense problems (tens of
rows), done in LAPACK without the thread pool of a large BLAS call.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray
from scipy.linalg import lapack

__all__ = ["StabilityVerdict", "active_set", "reduced_hessian", "reduced_hessian_test"]

ACTIVE_MULTIPLIER = 1e-8
"""An inequality whose multiplier exceeds this (in E0 units) is active."""
ACTIVE_GAP = 1e-7
"""An inequality within this of its bound is active."""
STABLE_EIGENVALUE = 1e-9
"""Smallest reduced-Hessian eigenvalue (E0 per scaled variable²) that counts as positive."""
_RANK_TOL = 1e-10
"""Relative size of a diagonal entry of R below which the active rows count as dependent."""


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
        most negative curvature along the constraints.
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
    multiplier exceeds ``ACTIVE_MULTIPLIER`` or whose gap is below ``ACTIVE_GAP``.

    Parameters
    ----------
    g, lbg, lam_g : ndarray, shape (ng,)
        Constraint values, lower bounds and multipliers (equalities first).
    n_eq : int
        Number of equalities.
    """
    active = np.ones(g.shape[0], dtype=bool)
    ineq = slice(n_eq, None)
    active[ineq] = (np.abs(lam_g[ineq]) > ACTIVE_MULTIPLIER) | (g[ineq] - lbg[ineq] < ACTIVE_GAP)
    return active


def _null_space(a: NDArray[np.float64], nx: int) -> NDArray[np.float64]:
    na = a.shape[0]
    if na == 0:
        return np.eye(nx)
    if na >= nx:
        return scipy.linalg.null_space(a)
    qr, tau, _, info = lapack.dgeqrf(a.T)
    diag = np.abs(np.diag(qr))
    if info != 0 or not diag.min() > _RANK_TOL * max(diag.max(), 1.0):
        return scipy.linalg.null_space(a)
    full = np.zeros((nx, nx), order="F")
    full[:, :na] = qr
    q, _, info = lapack.dorgqr(full, tau, overwrite_a=1)
    if info != 0:
        return scipy.linalg.null_space(a)
    return q[:, na:]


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
    """
    nx = hess.shape[0]
    if symmetry is not None and np.linalg.norm(symmetry) > 1e-9:
        a = np.vstack([a, symmetry / np.linalg.norm(symmetry)])
    z = _null_space(a, nx)
    act = np.zeros(0, dtype=bool) if active is None else active
    if z.shape[1] == 0:
        return StabilityVerdict(True, np.inf, np.zeros(nx), act)
    hz = z.T @ (0.5 * (hess + hess.T)) @ z
    w, v = _lowest_eigenpair(np.asfortranarray(hz))
    direction = z @ v
    direction /= np.linalg.norm(direction)
    return StabilityVerdict(bool(w > STABLE_EIGENVALUE), w, direction, act)


def reduced_hessian_test(
    hess: NDArray[np.float64],
    jac: NDArray[np.float64],
    g: NDArray[np.float64],
    lbg: NDArray[np.float64],
    lam_g: NDArray[np.float64],
    n_eq: int,
    symmetry: NDArray[np.float64] | None = None,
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
    """
    active = active_set(g, lbg, lam_g, n_eq)
    return reduced_hessian(hess, jac[active], symmetry, active)
