"""Sensitivities of a forward equilibrium to the loads, by the implicit function theorem.

At a strict local minimum with active constraints A (the equalities and the inequalities that are
at their bound or carry a multiplier), the KKT conditions

    ∇ₓL(x, λ, p) = ∇ₓf + J_Aᵀ λ_A = 0,      g_A(x, p) = b_A

define x(p) and λ(p) implicitly. Differentiating them,

    [ H    J_Aᵀ ] [ dx/dp ]     [ ∂(∇ₓL)/∂p ]
    [ J_A  0    ] [ dλ/dp ] = − [ ∂g_A/∂p   ],

with H the Hessian of the Lagrangian. The matrix is non-singular exactly when the reduced Hessian
is positive definite and the active Jacobian has full rank, i.e. at the stable equilibria the
second-order test accepts, so one evaluation gives both the stability verdict and the derivatives
of the tip and of every sphere centre with respect to all 18 parameters (``PARAM_SLICES``).

Second derivatives along one direction dp come from differentiating the same conditions twice,
with the same matrix: K·(d²x, d²λ) = −d²G[(dx, dp, dλ), (dx, dp, dλ)], a directional derivative
of G = (∇ₓL, g_A) that CasADi evaluates without forming any third-derivative tensor. They give a
second-order predictor x(p + dp) ≈ x + x_p dp + ½ x_pp[dp, dp] and the curvature of the tip's
path (the planner's geodesic correction).

The derivatives are those of the branch the equilibrium is on, with the active set held fixed; at
a fold (smallest reduced eigenvalue → 0) they grow without bound, which is what they should do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..models.base import SymbolicModel
from . import lapack
from .codegen import compiled_by_policy, newton_functions
from .fastcall import DenseCall
from .stability import StabilityVerdict, reduced_hessian_test

__all__ = ["EquilibriumSensitivity", "KKTSensitivity", "SecondOrder"]


@dataclass(frozen=True)
class EquilibriumSensitivity:
    """Derivatives of one equilibrium with respect to the parameter vector ``p`` (18,).

    Attributes
    ----------
    tip : ndarray, shape (3,)
        Tip in m.
    positions : ndarray, shape (n, 3)
        Sphere centres in m.
    dtip_dp : ndarray, shape (3, 18)
        d(tip)/dp: m per unit of each parameter (m/m for ``mag_pos``, m/(A m²) for ``mag_mom``).
    dpositions_dp : ndarray, shape (n, 3, 18)
        d(centre)/dp of every sphere, same units.
    dx_dp : ndarray, shape (nx, 18)
        Derivatives of the scaled decision variables (for a first-order predictor).
    dlam_dp : ndarray, shape (ng, 18)
        Derivatives of the constraint multipliers (zero rows for inactive inequalities).
    verdict : StabilityVerdict
        The second-order test at the same point (same matrices).
    regular : bool
        The KKT matrix was factorized (False: it is singular, e.g. an axially symmetric load
        or an equilibrium at a fold; least squares was used and the derivatives are unreliable).
    """

    tip: NDArray[np.float64]
    positions: NDArray[np.float64]
    dtip_dp: NDArray[np.float64]
    dpositions_dp: NDArray[np.float64]
    dx_dp: NDArray[np.float64]
    dlam_dp: NDArray[np.float64]
    verdict: StabilityVerdict
    regular: bool
    point: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] = field(
        repr=False, default=()
    )
    """(x, p, lam_g) where the derivatives were taken."""
    factor: Any = field(repr=False, default=None)
    """The KKT matrix's LU factors (or the matrix itself when singular) and the active mask."""


@dataclass(frozen=True)
class SecondOrder:
    """Second directional derivatives of an equilibrium along one parameter direction.

    For p(s) with p'(0) = ``dp`` and p''(0) = ``ddp``: x''(0), tip''(0) and the centres''(0).

    Attributes
    ----------
    dx2 : ndarray, shape (nx,)
    dtip2 : ndarray, shape (3,)
        m per (unit of s)².
    dpositions2 : ndarray, shape (n, 3)
        m per (unit of s)².
    """

    dx2: NDArray[np.float64]
    dtip2: NDArray[np.float64]
    dpositions2: NDArray[np.float64]


class KKTSensitivity:
    """The CasADi functions of the implicit-function derivatives of a model, built once.

    Parameters
    ----------
    model : SymbolicModel
        The forward model (its objective, constraints, tip and positions).
    """

    def __init__(self, model: SymbolicModel) -> None:
        self.model = model
        x, p, g = model.x, model.p, model.g
        lam = ca.SX.sym("lam", g.numel())
        grad_l = ca.gradient(model.objective + ca.dot(lam, g), x)
        pos = ca.reshape(model.positions.T, -1, 1)  # sphere-major: (x1, y1, z1, x2, ...)
        self._n = int(model.positions.shape[0])
        # H, J and g are the forward solver's KKT function (compiled with it, its Hessian
        # assembled from the model's kernels); the rest is small
        kkt, why, _ = newton_functions(model)
        self.kkt_function = kkt["kkt"]
        """The KKT function evaluated (a forward solver with this very function may hand over
        its values, :meth:`evaluate`)."""
        self._kkt = DenseCall(self.kkt_function)
        outs = [
            ca.jacobian(grad_l, p),
            ca.jacobian(g, p),
            model.tip,
            ca.jacobian(model.tip, x),
            ca.jacobian(model.tip, p),
            pos,
            ca.jacobian(pos, x),
            ca.jacobian(pos, p),
        ]
        first = ca.Function("kkt_sensitivity", [x, p, lam], outs)
        # second directional derivatives along w' = (dx, dp, dλ), plus the p'' term
        dx, dp, dlam, ddp = (
            ca.SX.sym(k, v.numel()) for k, v in (("dx", x), ("dp", p), ("dl", lam), ("ddp", p))
        )
        big = ca.vertcat(grad_l, g)
        w, dw = ca.vertcat(x, p, lam), ca.vertcat(dx, dp, dlam)
        wxp, dwxp = ca.vertcat(x, p), ca.vertcat(dx, dp)

        def second(expr: ca.SX, ww: ca.SX, dww: ca.SX) -> ca.SX:
            return ca.jtimes(ca.jtimes(expr, ww, dww), ww, dww) + ca.jtimes(expr, p, ddp)

        second_fn = ca.Function(
            "kkt_second",
            [x, p, lam, dx, dp, dlam, ddp],
            [second(big, w, dw), second(model.tip, wxp, dwxp), second(pos, wxp, dwxp)],
        )
        # compiled as the forward solver's functions are (magchain.solve.codegen): the planners
        # evaluate both at every Gauss-Newton iteration
        compiled, why_not, _ = compiled_by_policy([first, second_fn], "magchain_sensitivity")
        first, second_fn = compiled or (first, second_fn)
        self.codegen = "compiled" if compiled and not why else f"interpreted: {why or why_not}"
        """Which path the functions run, as the forward solver's ``codegen``."""
        self._fn = DenseCall(first)
        self._fn2 = DenseCall(second_fn)

    def evaluate(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam_g: NDArray[np.float64],
        symmetry: NDArray[np.float64] | None = None,
        kkt: tuple[NDArray[np.float64], ...] | None = None,
        verdict: StabilityVerdict | None = None,
    ) -> EquilibriumSensitivity:
        """Derivatives and stability verdict at the KKT point (``x``, ``lam_g``) for ``p``.

        Parameters
        ----------
        x : ndarray, shape (nx,)
            Scaled decision variables of a converged forward solve.
        p : ndarray, shape (18,)
            Its parameter vector.
        lam_g : ndarray, shape (ng,)
            Its constraint multipliers.
        symmetry : ndarray, shape (nx,) or None
            Generator of a continuous symmetry of the loads (see
            :meth:`magchain.solve.forward.ForwardSolver.symmetry_generator`), for the verdict.
        kkt : tuple or None
            (H, J, g) at this point from :attr:`kkt_function` (what a forward solver kept of
            its stability test, :meth:`~magchain.solve.forward.ForwardSolver.kept_kkt`), or
            None to evaluate them here.
        verdict : StabilityVerdict or None
            The reduced-Hessian test of these values with ``symmetry``, where the caller has it
            (:meth:`~magchain.solve.forward.ForwardSolver.kept_verdict`), or None to test here.
        """
        model = self.model
        x = np.asarray(x, dtype=float).ravel()
        p = np.asarray(p, dtype=float).ravel()
        lam_g = np.asarray(lam_g, dtype=float).ravel()
        hess, jac, g = kkt if kkt is not None else self._kkt(x, p, 1.0, lam_g)
        lxp, gp, tip, tip_x, tip_p, pos, pos_x, pos_p = self._fn(x, p, lam_g)
        hess = 0.5 * (hess + hess.T)
        if verdict is None:
            verdict = reduced_hessian_test(
                hess, jac, g, model.lbg, lam_g, model.n_eq, symmetry=symmetry
            )
        active = verdict.active
        ja = jac[active]
        nx, na = hess.shape[0], ja.shape[0]
        kkt = np.block([[hess, ja.T], [ja, np.zeros((na, na))]])
        rhs = -np.vstack([lxp, gp[active]])
        factor: Any
        try:
            # LAPACK's LU straight (what scipy.linalg.lu_factor and lu_solve call, without
            # their wrappers' checks): a zero pivot (info > 0) is a singular matrix
            lu = _getrf(kkt)
            sol = _getrs(lu, rhs)
            if not np.all(np.isfinite(sol)):
                raise np.linalg.LinAlgError("non-finite solution")
            regular, factor = True, ("lu", lu, active)
        except np.linalg.LinAlgError:
            sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
            regular, factor = False, ("lstsq", kkt, active)
        dx = sol[:nx]
        dlam = np.zeros((g.shape[0], rhs.shape[1]))
        dlam[active] = sol[nx:]
        return EquilibriumSensitivity(
            tip=tip.ravel(),
            positions=pos.reshape(self._n, 3),
            dtip_dp=tip_x @ dx + tip_p,
            dpositions_dp=(pos_x @ dx + pos_p).reshape(self._n, 3, -1),
            dx_dp=dx,
            dlam_dp=dlam,
            verdict=verdict,
            regular=regular,
            point=(x, p, lam_g),
            factor=(factor, tip_x, pos_x),
        )

    def second_order(
        self,
        sens: EquilibriumSensitivity,
        dp: NDArray[np.float64],
        ddp: NDArray[np.float64] | None = None,
    ) -> SecondOrder:
        """Second derivatives at ``sens``'s point along p(s) with p' = ``dp``, p'' = ``ddp``.

        Parameters
        ----------
        sens : EquilibriumSensitivity
            From :meth:`evaluate` of this object.
        dp, ddp : ndarray, shape (18,)
            First and second derivatives of the parameters along the path (``ddp`` None: 0,
            a straight line in parameter space).
        """
        x, p, lam = sens.point
        dp = np.asarray(dp, dtype=float).ravel()
        ddp = np.zeros_like(dp) if ddp is None else np.asarray(ddp, dtype=float).ravel()
        (kind, mat, active), tip_x, pos_x = sens.factor
        dx = sens.dx_dp @ dp
        dlam = sens.dlam_dp @ dp
        big2, tip2, pos2 = self._fn2(x, p, lam, dx, dp, dlam, ddp)
        nx = x.shape[0]
        rhs = -np.concatenate([big2[:nx], big2[nx:][active]])
        if kind == "lu":
            sol = _getrs(mat, rhs)
        else:
            sol = np.linalg.lstsq(mat, rhs, rcond=None)[0]
        dx2 = sol[:nx]
        return SecondOrder(
            dx2=dx2,
            dtip2=tip2 + tip_x @ dx2,
            dpositions2=(pos2 + pos_x @ dx2).reshape(self._n, 3),
        )


def _getrf(a: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    """The LU factorization (lu, piv) of ``a``; ``LinAlgError`` for a zero pivot."""
    lu, piv, info = lapack.dgetrf(a)
    if info != 0:
        raise np.linalg.LinAlgError(f"singular matrix (getrf info {info})")
    return lu, piv


def _getrs(
    lu: tuple[NDArray[np.float64], NDArray[np.int32]], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The solution of A x = ``b`` from A's factorization ``lu`` (:func:`_getrf`)."""
    x, info = lapack.dgetrs(lu[0], lu[1], b)
    if info != 0:
        raise np.linalg.LinAlgError(f"getrs info {info}")
    return x
