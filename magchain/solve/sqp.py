"""CasADi's ``sqpmethod`` (exact Hessian, the ``qrqp`` active-set QP solver) as a forward method.

Two details make SQP work on the ball chain NLP, both found by trying the alternatives:

- **Convexifying the QPs without moving the solution.** The Hessian of the Lagrangian is
  indefinite in the full space (the unit-length and contact multipliers put negative curvature
  on directions that leave the constraints) although it is positive definite on their tangent
  space at a minimum. qpOASES and qrqp then return useless steps (the SQP stops with
  ``Search_Direction_Becomes_Too_Small``), and convexification by regularization or eigenvalue
  clipping turns the steps into slow gradient steps. Adding ``(ρ/2)·|g_eq(x)|²`` to the objective
  (an augmented-Lagrangian term, ``AUGMENT`` = ρ in E0 units) adds ρ·JᵀJ to the Hessian, which
  makes it positive definite in the full space, and changes neither the feasible set, nor the
  solution, nor the multipliers (its gradient ρ·Jᵀg_eq vanishes on the constraints).
- **Warm starts with only the active multipliers.** Multipliers of inactive inequalities from an
  interior-point solution are tiny but non-zero; qrqp takes them as active constraints and stalls.
  They are set to zero before a warm start.

qpOASES with the same settings fails from the straight chain; the ``qrqp`` QP solver (part of
CasADi) converges in 13–17 SQP iterations cold and 3–4 warm on the validation chain.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from .forward import ForwardSolver, NlpOutcome
from .ipopt import quiet_options
from .stability import active_set

__all__ = ["AUGMENT", "SqpSolver"]

AUGMENT = 10.0
"""ρ of the augmented-Lagrangian term (E0 units per scaled constraint²)."""


class SqpSolver(ForwardSolver):
    """The forward statics solved by CasADi ``sqpmethod`` with ``qrqp``.

    Parameters
    ----------
    model : SymbolicModel
    options : SolverOptions
        ``tol`` is the primal and dual tolerance, ``max_iter`` the SQP iteration limit.
    """

    method = "sqp"
    plugin = "sqpmethod"

    def _nlpsol_options(self, warm: bool) -> dict[str, Any]:
        o = self.options
        return {
            "qpsol": "qrqp",
            "qpsol_options": {
                "print_iter": False,
                "print_header": False,
                "print_info": False,
                "error_on_fail": False,
                "max_iter": 200,
            },
            "hessian_approximation": o.hessian,
            "max_iter": o.max_iter,
            "tol_pr": o.tol,
            "tol_du": o.tol,
            **quiet_options(),
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "error_on_fail": False,
        }

    def _build_solvers(self) -> None:
        model = self.model
        geq = model.g[: model.n_eq]
        f = model.objective + 0.5 * AUGMENT * ca.dot(geq, geq)
        nlp = {"x": model.x, "p": model.p, "f": f, "g": model.g}
        self._cold = ca.nlpsol("sqp", self.plugin, nlp, self._nlpsol_options(False))
        self._warm = self._cold

    def _nlpsol_call(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64],
        lam_g0: NDArray[np.float64] | None,
        warm: bool,
        box: NDArray[np.float64] | None,
        escape: bool = False,
    ) -> NlpOutcome:
        if warm and lam_g0 is not None:
            lam = np.array(lam_g0, dtype=float)
            g = self.evaluate(x0, p)["g"]
            lam[~active_set(g, self.model.lbg, lam, self.model.n_eq)] = 0.0
            lam_g0 = lam
        return super()._nlpsol_call(p, x0, lam_g0, warm, box, escape)
