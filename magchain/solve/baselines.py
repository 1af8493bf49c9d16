"""The baselines a user would otherwise write: scipy's SLSQP and trust-constr, exact derivatives.

The same NLP as the other methods (the model's scaled objective and constraints, the reach box as
variable bounds, the same start point), with the objective, its gradient, the constraints, their
Jacobian and, for trust-constr, the Hessians of the objective and of the constraints all
evaluated from CasADi. The constraint multipliers for the stability test are recovered from the
stationarity condition ∇f + Aᵀλ = 0 on the active constraints (least squares, exact at a KKT
point), so that every method is judged by the same second-order test.
"""

from __future__ import annotations

import warnings
from dataclasses import replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..models.base import SymbolicModel
from .fastcall import DenseCall
from .forward import ForwardSolver, NlpOutcome, SolverOptions
from .stability import active_set

__all__ = ["ScipySolver"]

ALGORITHMS = {"slsqp": "SLSQP", "trust-constr": "trust-constr"}


class ScipySolver(ForwardSolver):
    """The forward statics solved by ``scipy.optimize.minimize``.

    Parameters
    ----------
    model : SymbolicModel
    options : SolverOptions
        ``tol`` is SLSQP's ``ftol`` and trust-constr's ``gtol``/``xtol``; ``max_iter`` the
        iteration limit.
    algorithm : str
        ``"slsqp"`` or ``"trust-constr"``.
    """

    def __init__(
        self,
        model: SymbolicModel,
        options: SolverOptions | None = None,
        algorithm: str = "slsqp",
    ) -> None:
        if algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {', '.join(ALGORITHMS)}")
        self.algorithm = algorithm
        self.method = f"scipy-{algorithm}"
        super().__init__(model, options)

    def _build_solvers(self) -> None:
        m = self.model
        x, p, g = m.x, m.p, m.g
        f = m.objective
        self._fg = DenseCall(ca.Function("f_grad", [x, p], [f, ca.gradient(f, x)]))
        self._cons = DenseCall(ca.Function("g_jac", [x, p], [g, ca.densify(ca.jacobian(g, x))]))
        if self.algorithm == "trust-constr":
            v = ca.SX.sym("v", g.numel())
            hess_f = m.hessian(ca.SX(1.0), ca.SX.zeros(g.numel()))
            self._hf = DenseCall(ca.Function("hess_f", [x, p], [ca.densify(hess_f)]))
            self._hg = DenseCall(
                ca.Function("hess_g", [x, p, v], [ca.densify(m.hessian(ca.SX(0.0), v))])
            )

    def _nlpsol_call(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64],
        lam_g0: NDArray[np.float64] | None,
        warm: bool,
        box: NDArray[np.float64] | None,
        escape: bool = False,
    ) -> NlpOutcome:
        import scipy.optimize  # only the baselines need it (import time of the CLI)

        m, o = self.model, self.options
        n_eq = m.n_eq
        lbg = m.lbg
        cache: dict[str, Any] = {}

        def cons(xv):
            key = xv.tobytes()
            if cache.get("key") != key:
                cache["key"] = key
                cache["g"], cache["jac"] = self._cons(xv, p)
            return cache["g"], cache["jac"]

        def fun(xv):
            f, grad = self._fg(xv, p)
            return float(f[0]), grad

        bounds = None if box is None else scipy.optimize.Bounds(-box, box)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # scipy's own notes on the problem's conditioning
            if self.algorithm == "slsqp":
                res = scipy.optimize.minimize(
                    fun,
                    x0,
                    jac=True,
                    method="SLSQP",
                    bounds=bounds,
                    constraints=[
                        {
                            "type": "eq",
                            "fun": lambda xv: cons(xv)[0][:n_eq],
                            "jac": lambda xv: cons(xv)[1][:n_eq],
                        },
                        {
                            "type": "ineq",
                            "fun": lambda xv: cons(xv)[0][n_eq:] - lbg[n_eq:],
                            "jac": lambda xv: cons(xv)[1][n_eq:],
                        },
                    ],
                    options={"ftol": o.tol, "maxiter": o.max_iter},
                )
            else:
                nlc = scipy.optimize.NonlinearConstraint(
                    lambda xv: cons(xv)[0],
                    lbg,
                    m.ubg,
                    jac=lambda xv: cons(xv)[1],
                    hess=lambda xv, v: self._hg(xv, p, v)[0],
                )
                res = scipy.optimize.minimize(
                    fun,
                    x0,
                    jac=True,
                    hess=lambda xv: self._hf(xv, p)[0],
                    method="trust-constr",
                    bounds=bounds,
                    constraints=[nlc],
                    options={"gtol": o.tol, "xtol": o.tol, "maxiter": o.max_iter},
                )
        xs = np.asarray(res.x, dtype=float)
        g, jac = self._cons(xs, p)
        _, grad = self._fg(xs, p)
        lam = np.zeros(lbg.shape[0])
        active = active_set(g, lbg, lam, n_eq)
        a = jac[active]
        if a.shape[0]:
            lam[active] = -np.linalg.lstsq(a.T, grad, rcond=None)[0]
        ok = bool(res.success) and self.violation(g) < o.feasibility_tol
        status = str(res.message).strip()
        return NlpOutcome(xs, lam, float(res.fun), ok, status, int(getattr(res, "nit", -1)))

    def with_options(self, **changes: Any) -> ScipySolver:
        """A new solver of the same model and algorithm with some options changed."""
        return ScipySolver(self.model, replace(self.options, **changes), self.algorithm)
