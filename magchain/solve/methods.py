"""The method ladder: interchangeable solvers of one symbolic model, chosen by name.

Every method solves the same NLP (:class:`magchain.models.base.SymbolicModel`) from the same start
point, applies the same second-order stability test and returns the same
:class:`magchain.results.Equilibrium` with its ``method`` field set:

==================  ==============================================================================
name                what it is
==================  ==============================================================================
newton              (default) Newton steps on the KKT system of the previous solution's active set
                    for continuation steps, projected Newton descent for cold solves
                    (:mod:`~magchain.solve.descent`), IPOPT as the fallback of both
                    (:class:`~magchain.solve.newton.NewtonSolver`); its functions compiled where
                    a C compiler is found (:class:`~magchain.solve.codegen.AutoNewton`)
ipopt               IPOPT, exact Hessian, tuned warm starts
                    (:class:`~magchain.solve.forward.ForwardSolver`)
ipopt-lbfgs         IPOPT with its limited-memory (L-BFGS) Hessian
sqp                 CasADi ``sqpmethod`` with the ``qrqp`` QP solver
                    (:class:`~magchain.solve.sqp.SqpSolver`)
ipopt-codegen       IPOPT on C code generated from the graph, compiled once and cached
newton-codegen      Newton steps and IPOPT fallback on compiled code
                    (:mod:`magchain.solve.codegen`; both fall back to the graphs without a compiler)
scipy-slsqp         baseline: scipy SLSQP with exact CasADi derivatives
scipy-trust-constr  baseline: scipy trust-constr with exact CasADi derivatives and Hessians
                    (:class:`~magchain.solve.baselines.ScipySolver`)
==================  ==============================================================================

Use :func:`make_method` (it validates the name) or ``METHODS[name](model)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from functools import partial
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..models.base import SymbolicModel
from ..results import Equilibrium
from .baselines import ScipySolver
from .codegen import AutoNewton, CodegenIpopt, CodegenNewton
from .forward import ForwardSolver, SolverOptions
from .sqp import SqpSolver
from .stability import StabilityVerdict

__all__ = ["BASELINES", "DEFAULT_METHOD", "METHODS", "Method", "check_method", "make_method"]


@runtime_checkable
class Method(Protocol):
    """What every forward method provides (:class:`ForwardSolver` is the reference).

    Attributes
    ----------
    name : str
        The registry name, also written to ``Equilibrium.method``.
    model : SymbolicModel
        The model it solves.
    build_time_s : float
        Wall time in s spent building its solvers and functions.
    """

    name: str
    model: SymbolicModel
    build_time_s: float

    def solve(
        self,
        p: NDArray[np.float64],
        x0: NDArray[np.float64] | None = None,
        lam_g0: NDArray[np.float64] | None = None,
        *,
        warm: bool = True,
        stability: bool = True,
        escape: bool = True,
        certify: bool = False,
    ) -> Equilibrium:
        """Equilibrium for parameters ``p`` (shape (18,)) from ``x0`` (None: straight);
        ``certify``: a stable verdict may be a certificate, ``min_eigenvalue`` NaN."""
        ...

    def stability(
        self,
        x: NDArray[np.float64],
        p: NDArray[np.float64],
        lam_g: NDArray[np.float64],
        certify: bool = False,
    ) -> StabilityVerdict:
        """The reduced-Hessian test at ``x`` with multipliers ``lam_g``."""
        ...

    def evaluate(self, x: NDArray[np.float64], p: NDArray[np.float64]) -> dict[str, Any]:
        """Positions (m), dipoles, tip (m) and energy terms (J) at ``x``."""
        ...


def _ipopt_lbfgs(model: SymbolicModel, options: SolverOptions | None = None) -> ForwardSolver:
    return ForwardSolver(model, replace(options or SolverOptions(), hessian="limited-memory"))


METHODS: dict[str, Callable[..., Method]] = {
    "ipopt": ForwardSolver,
    "ipopt-lbfgs": _ipopt_lbfgs,
    "sqp": SqpSolver,
    "newton": AutoNewton,
    "ipopt-codegen": CodegenIpopt,
    "newton-codegen": CodegenNewton,
    "scipy-slsqp": partial(ScipySolver, algorithm="slsqp"),
    "scipy-trust-constr": partial(ScipySolver, algorithm="trust-constr"),
}
"""Method name -> ``factory(model, options=None) -> Method`` (every one a
:class:`~magchain.solve.forward.ForwardSolver`)."""

DEFAULT_METHOD = "newton"
"""The method ``magchain solve`` and :func:`magchain.scenes.solvers.solver_for` use."""

BASELINES = ("scipy-slsqp", "scipy-trust-constr")
"""Methods that are references for speed, not for use."""


def check_method(name: str) -> str:
    """``name`` if it is a registered method.

    Raises
    ------
    InputError
        ``name`` is not in :data:`METHODS` (key ``method``).
    """
    if not isinstance(name, str) or name not in METHODS:
        known = ", ".join(METHODS)
        raise InputError("method", f"unknown method {name!r} (known: {known})")
    return name


def make_method(
    name: str, model: SymbolicModel, options: SolverOptions | None = None
) -> ForwardSolver:
    """The method ``name`` built for ``model`` (with solver ``options``).

    Raises
    ------
    InputError
        ``name`` is not in :data:`METHODS` (key ``method``).
    """
    return METHODS[check_method(name)](model, options)
