"""The forward solver of a robot at a model rung with a method, built on first use and cached."""

from __future__ import annotations

from typing import Any

from ..cache import BuildCache
from ..models.factory import build_model
from ..solve.forward import ForwardSolver, SolverOptions
from ..solve.methods import DEFAULT_METHOD, check_method, make_method

__all__ = ["solver_for"]

_SOLVERS: BuildCache[ForwardSolver] = BuildCache()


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

    def build() -> ForwardSolver:
        check_method(method)
        return make_method(method, build_model(robot, rung), opts)

    return _SOLVERS.get((robot, rung, opts, method), build)
