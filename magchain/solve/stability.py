"""Second-order test of a stationary point: is it a minimum or a saddle?

IPOPT returns a KKT point. It is a strict local minimum when the Hessian of the Lagrangian,
reduced to the null space of the active constraints' Jacobian, is positive definite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

__all__ = ["StabilityVerdict", "reduced_hessian_test"]

ACTIVE_MULTIPLIER = 1e-8
"""An inequality whose multiplier exceeds this (in E0 units) is active."""
ACTIVE_GAP = 1e-7
"""An inequality within this of its bound is active."""
STABLE_EIGENVALUE = 1e-9
"""Smallest reduced-Hessian eigenvalue (E0 per scaled variable²) that counts as positive."""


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
    active = np.ones(g.shape[0], dtype=bool)
    ineq = slice(n_eq, None)
    active[ineq] = (np.abs(lam_g[ineq]) > ACTIVE_MULTIPLIER) | (g[ineq] - lbg[ineq] < ACTIVE_GAP)
    a = jac[active]
    if symmetry is not None and np.linalg.norm(symmetry) > 1e-9:
        a = np.vstack([a, symmetry / np.linalg.norm(symmetry)])
    z = scipy.linalg.null_space(a) if a.shape[0] else np.eye(hess.shape[0])
    if z.shape[1] == 0:
        return StabilityVerdict(True, np.inf, np.zeros(hess.shape[0]), active)
    hz = z.T @ (0.5 * (hess + hess.T)) @ z
    w, v = np.linalg.eigh(hz)
    direction = z @ v[:, 0]
    direction /= np.linalg.norm(direction)
    return StabilityVerdict(bool(w[0] > STABLE_EIGENVALUE), float(w[0]), direction, active)
