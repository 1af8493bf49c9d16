"""The forward solver of a robot at a model rung with a method, built on first use and cached."""

from __future__ import annotations

from typing import Any

from ..models.factory import build_model
from ..solve.forward import ForwardSolver, SolverOptions
from ..solve.methods import DEFAULT_METHOD, check_method, make_method

__all__ = ["solver_for"]

_SOLVERS: dict[tuple[Any, str, SolverOptions, str], ForwardSolver] = {}


def solver_for(
    robot: Any,
    rung: str = "full",
    options: SolverOptions | None = None,
    method: str = DEFAULT_METHOD,
) -> ForwardSolver:
    """The forward solver of ``robot`` at model rung ``rung``, built on first use and cached.

    ``method`` names a method of :data:`magchain.solve.methods.METHODS` built on
    :class:`ForwardSolver` (default: Newton steps for continuation, IPOPT for cold solves and
    as the fallback); an unknown name raises :class:`~magchain.errors.InputError`.
    """
    opts = options or SolverOptions()
    key = (robot, rung, opts, method)
    if key not in _SOLVERS:
        check_method(method)
        _SOLVERS[key] = make_method(method, build_model(robot, rung), opts)
    return _SOLVERS[key]
