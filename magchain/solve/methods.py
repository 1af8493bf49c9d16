"""The method ladder: interchangeable solvers of one symbolic model, chosen by name.

Every method solves the same NLP (:class:`magchain.models.base.SymbolicModel`) from the same start
point, applies the same second-order stability test and returns the same
:class:`magchain.results.Equilibrium` with its ``method`` field set:

==================  ==============================================================================
name                what it is
==================  ==============================================================================
ipopt               IPOPT, exact Hessian, tuned warm starts (:class:`ForwardSolver`)
ipopt-lbfgs         IPOPT with its limited-memory (L-BFGS) Hessian
==================  ==============================================================================

Use :func:`make_method` (it validates the name) or ``METHODS[name](model)``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..models.base import SymbolicModel
from ..results import Equilibrium
from .forward import ForwardSolver, SolverOptions
from .stability import StabilityVerdict

__all__ = ["DEFAULT_METHOD", "METHODS", "Method", "make_method"]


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
    ) -> Equilibrium:
        """Equilibrium for parameters ``p`` (shape (18,)) from ``x0`` (None: straight)."""
        ...

    def stability(
        self, x: NDArray[np.float64], p: NDArray[np.float64], lam_g: NDArray[np.float64]
    ) -> StabilityVerdict:
        """The reduced-Hessian test at ``x`` with multipliers ``lam_g``."""
        ...

    def evaluate(self, x: NDArray[np.float64], p: NDArray[np.float64]) -> dict[str, Any]:
        """Positions (m), dipoles, tip (m) and energy terms (J) at ``x``."""
        ...


def _ipopt(model: SymbolicModel) -> Method:
    return ForwardSolver(model)


def _ipopt_lbfgs(model: SymbolicModel) -> Method:
    return ForwardSolver(model, SolverOptions(hessian="limited-memory"))


METHODS: dict[str, Callable[[SymbolicModel], Method]] = {
    "ipopt": _ipopt,
    "ipopt-lbfgs": _ipopt_lbfgs,
}
"""Method name -> ``factory(model) -> Method``."""

DEFAULT_METHOD = "ipopt"
"""The method ``magchain solve`` uses."""


def make_method(name: str, model: SymbolicModel) -> Method:
    """The method ``name`` built for ``model``.

    Raises
    ------
    InputError
        ``name`` is not in :data:`METHODS` (key ``method``).
    """
    try:
        factory = METHODS[name]
    except (KeyError, TypeError):
        known = ", ".join(sorted(METHODS))
        raise InputError("method", f"unknown method {name!r} (known: {known})") from None
    return factory(model)
