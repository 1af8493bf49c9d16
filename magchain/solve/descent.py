"""Projected Newton descent: a solve from a start point without multipliers (a cold solve).

The forward NLP minimizes the energy f(x) on the manifold of the equality constraints c(x) = 0
(contacts and unit dipoles), with inequalities (no interpenetration, the catheter) that are
inactive at most equilibria. From the straight chain, IPOPT needs 10–25 iterations of an
interior-point method whose bookkeeping costs as much as the model's Hessian; this iteration
needs about as many Newton steps, each one Hessian, one dense factorization, an evaluation of
the energy and its gradient, and a few cheap evaluations of the constraints:

1. Project the point onto c = 0 by Gauss–Newton steps x ← x − Aᵀ(AAᵀ)⁻¹c (A = ∂c/∂x), so
   every iterate is feasible and the energy alone decides a line search (no merit function and
   no Maratos effect: a step along the tangent that leaves the manifold comes back to it).
2. Take the least-squares multipliers λ = −(AAᵀ)⁻¹A∇f, the Lagrangian's gradient ∇L = ∇f + Aᵀλ
   (zero at a KKT point) and the Hessian H of the Lagrangian at (x, λ).
3. Make H positive definite on the tangent space: the smallest δ ≥ 0 (0, else from
   ``DELTA_MIN`` up by 8×) for which the Cholesky factorization of H + δI + ρAᵀA succeeds.
4. Step along the tangent: ``[[H + δI, Aᵀ], [A, 0]] [dx; μ] = [−∇L; 0]``, a descent direction
   (∇L·dx < 0) once the reduced Hessian is positive definite; its largest component is cut to
   ``max_step``. All of it is dense linear algebra, used where it pays (:func:`descent_pays`).
5. Backtrack (halving) from the full step until the projected point lowers f by the Armijo rule.

It stops when max|∇L| <= ``tol``. It models no inequality: a trial point that violates one
ends it, and so do too many iterations and a failed projection or line search, each with its
reason; the caller (:class:`magchain.solve.newton.NewtonSolver`) hands the solve to IPOPT,
as it does with a point that is not a minimum (a straight chain stationary by symmetry).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import lapack
from .stability import hessian_scale

__all__ = [
    "DELTA_MIN",
    "DESCENT_MAX_WORK",
    "PROJECTION_TOL",
    "Constraints",
    "Descent",
    "Hessian",
    "Objective",
    "descend",
    "descent_pays",
]

PROJECTION_TOL = 1e-12
"""Largest equality violation (scaled) of a projected point."""
PROJECTION_MAX_ITER = 10
DELTA_MIN = 1e-4
"""First regularization tried when the reduced Hessian is not positive definite, relative to
the largest diagonal entry of H."""
ARMIJO = 1e-4
LINE_SEARCH_MAX = 30
DESCENT_MAX_WORK = 8000
"""Largest nx · n_eq for which the descent is used (:func:`descent_pays`)."""

Constraints = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], ...]]
"""``constraints(x) -> (c, A, s)``: the equality values (n_eq,), their Jacobian (n_eq, nx) and
the slacks of the inequalities (``g − lbg``, which must stay >= 0)."""
Objective = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]
"""``objective(x) -> (f, ∇f)``: the objective (shape (1,)) and its gradient (nx,)."""
Hessian = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]
"""``hessian(x, λ) -> H``: the Hessian (nx, nx) of f + λᵀc."""


@dataclass(frozen=True)
class Descent:
    """What :func:`descend` found.

    Attributes
    ----------
    x : ndarray, shape (nx,)
        The last iterate (feasible for the equalities).
    lam : ndarray, shape (n_eq,)
        Its least-squares multipliers.
    f : float
        Its objective.
    iterations : int
        Newton steps taken.
    reason : str
        Empty when it converged, else why it stopped.
    """

    x: NDArray[np.float64]
    lam: NDArray[np.float64]
    f: float
    iterations: int
    reason: str

    @property
    def converged(self) -> bool:
        """Whether ∇L reached the tolerance."""
        return not self.reason


def descent_pays(nx: int, n_eq: int) -> bool:
    """Whether the descent is expected to beat IPOPT on a problem of ``nx`` variables and
    ``n_eq`` equalities.

    Its algebra is dense: a step costs O(nx² · n_eq) (the range-space solve with n_eq right-hand
    sides, the Gram matrices AAᵀ of the projection), where IPOPT factors the sparse KKT matrix.
    In the bench suite (``magchain bench``, cold solves, the descent on every problem) it took
    0.23–0.71× IPOPT's time on the validation chain and up to 10 spheres, 0.28–1.06× at 20
    spheres (nx · n_eq = 4332), 0.81–1.05× on the 10-segment rods (2904), and 1.4–8.9× on
    everything larger (from 10584, the 20-segment rods).
    """
    return nx * n_eq <= DESCENT_MAX_WORK


def _project(
    x: NDArray[np.float64], constraints: Constraints
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None:
    """``x`` moved onto c = 0 (Gauss–Newton, minimum-norm steps), with A and the slacks there;
    None when it does not get within ``PROJECTION_TOL``."""
    for _ in range(PROJECTION_MAX_ITER):
        c, a, slack = constraints(x)
        if not c.size:
            return x, a, slack
        viol = float(np.abs(c).max())
        if viol <= PROJECTION_TOL:
            return x, a, slack
        if not math.isfinite(viol):
            return None
        _, y, info = lapack.dposv(a @ a.T, c, lower=0, overwrite_a=1)
        if info != 0:
            return None
        x = x - a.T @ y
    return None


def _multipliers(
    a: NDArray[np.float64], gf: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Least-squares multipliers λ = −(AAᵀ)⁻¹A∇f (NaN when AAᵀ is singular), and the smallest
    squared row norm of ``a`` (1 without rows): the diagonal of the same AAᵀ, a BLAS product
    that ``descent.c`` repeats bit for bit."""
    if a.shape[0] == 0:
        return np.zeros(0), 1.0
    gram = a @ a.T
    row_sq = float(gram.diagonal().min())
    _, lam, info = lapack.dposv(gram, a @ gf, lower=0, overwrite_a=1, overwrite_b=1)
    return (-lam if info == 0 else np.full(a.shape[0], np.nan)), row_sq


def _cholesky_shift(
    m: NDArray[np.float64], scale: float, last: float
) -> tuple[float, NDArray[np.float64]] | None:
    """The smallest δ of step 3 (module doc) for which ``m`` + δI is positive definite, starting
    from a third of the ``last`` one, and its Cholesky factor; None when no δ up to
    1e8 × ``scale`` will do."""
    delta = 0.0
    while delta <= 1e8 * scale:
        chol = np.array(m, order="F")
        if delta:
            chol[np.diag_indices(m.shape[0])] += delta
        chol, info = lapack.dpotrf(chol, lower=0, clean=0, overwrite_a=1)
        if info == 0:
            return delta, chol
        delta = max(DELTA_MIN * scale, last / 3.0) if delta == 0.0 else 8.0 * delta
    return None


def _tangent_step(
    h: NDArray[np.float64],
    a: NDArray[np.float64],
    grad_l: NDArray[np.float64],
    last: float,
    row_sq: float,
) -> tuple[NDArray[np.float64], float] | None:
    """Steps 3–4 (module doc): the regularized Newton step along the tangent space of the rows
    ``a`` (n_eq, nx) and its δ; None when H cannot be regularized or the system is singular.
    ``row_sq`` is the smallest squared row norm of ``a``, which the penalty ρ is measured in
    (:func:`~magchain.solve.stability.penalty_scales`).

    Adding ρAᵀA to H changes no step along the tangent space (A dx = 0), and makes H + ρAᵀA
    positive definite exactly when the reduced Hessian is, for ρ large enough (the first ρ of
    :func:`~magchain.solve.stability.certify_stable`, the same test): one Cholesky
    factorization M = H + δI + ρAᵀA is then both the inertia test and the solver, by
    dx = y − Wμ with My = −∇L, MW = Aᵀ, (AW)μ = Ay.
    """
    nx, na = h.shape[0], a.shape[0]
    if not row_sq > 0.0:
        return None
    scale = hessian_scale(h)
    m = h + (10.0 * scale / row_sq) * (a.T @ a) if na else h
    found = _cholesky_shift(m, scale, last)
    if found is None:
        return None
    delta, chol = found
    rhs = np.empty((nx, 1 + na), order="F")
    rhs[:, 0] = -grad_l
    rhs[:, 1:] = a.T
    sol, info = lapack.dpotrs(chol, rhs, lower=0, overwrite_b=1)
    if info != 0:
        return None
    y, w = sol[:, 0], sol[:, 1:]
    if not na:
        return y, delta
    _, mu, info = lapack.dposv(a @ w, a @ y, lower=0, overwrite_a=1, overwrite_b=1)
    return (y - w @ mu, delta) if info == 0 else None


def descend(
    x0: NDArray[np.float64],
    constraints: Constraints,
    objective: Objective,
    hessian: Hessian,
    *,
    tol: float,
    max_iter: int,
    max_step: float,
    slack_tol: float,
) -> Descent:
    """Minimize f on c(x) = 0 from ``x0`` by projected Newton descent (module doc).

    Parameters
    ----------
    x0 : ndarray, shape (nx,)
        Start point (scaled); need not be feasible.
    constraints, objective, hessian : callable
        The problem (:data:`Constraints`, :data:`Objective`, :data:`Hessian`); the objective
        is evaluated only at projected points.
    tol : float
        Stop when the largest component of ∇L is at most this.
    max_iter : int
        Newton steps before giving up.
    max_step : float
        Largest change of a variable in one step.
    slack_tol : float
        A step to a point where an inequality's slack is below −``slack_tol`` ends the descent
        (the equilibrium may have a contact, which this iteration does not model).
    """
    found = _project(np.array(x0, dtype=float), constraints)
    if found is None:
        x = np.array(x0, dtype=float)
        return Descent(x, np.zeros(0), float("nan"), 0, "start point cannot be made feasible")
    x, a, _ = found
    f_arr, gf = objective(x)
    f = float(f_arr[0])
    delta = 0.0
    for it in range(max_iter + 1):
        lam, row_sq = _multipliers(a, gf)
        grad_l = gf + a.T @ lam
        res = float(np.abs(grad_l).max())
        if not math.isfinite(res):
            return Descent(x, lam, f, it, "non-finite gradient")
        if res <= tol:
            return Descent(x, lam, f, it, "")
        if it == max_iter:
            break
        h = hessian(x, lam)
        step = _tangent_step(0.5 * (h + h.T), a, grad_l, delta, row_sq)
        if step is None:
            return Descent(x, lam, f, it, "Hessian cannot be regularized")
        dx, delta = step
        longest = float(np.abs(dx).max())
        if not math.isfinite(longest):
            return Descent(x, lam, f, it, "non-finite step")
        if longest > max_step:
            dx *= max_step / longest
        slope = min(float(grad_l @ dx), 0.0)
        alpha, accepted = 1.0, None
        for _ in range(LINE_SEARCH_MAX):
            trial = _project(x + alpha * dx, constraints)
            if trial is not None:
                if trial[2].size and float(trial[2].min()) < -slack_tol:
                    return Descent(x, lam, f, it, "an inequality becomes active")
                f_t, gf_t = objective(trial[0])
                if float(f_t[0]) <= f + ARMIJO * alpha * slope + 1e-14 * abs(f):
                    accepted = (trial[0], trial[1], float(f_t[0]), gf_t)
                    break
            alpha *= 0.5
        if accepted is None:
            return Descent(x, lam, f, it, "line search failed")
        x, a, f, gf = accepted
    return Descent(x, lam, f, max_iter, "no convergence")
