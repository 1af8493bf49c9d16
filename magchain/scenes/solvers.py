"""The forward solver of a robot at a model rung with a method, built on first use and cached."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..cache import BuildCache
from ..designs.registry import design_of
from ..models.factory import build_model
from ..solve.forward import ForwardSolver, SolverOptions
from ..solve.methods import DEFAULT_METHOD, check_method, make_method

__all__ = ["length_solver_for", "solver_for"]

_SOLVERS: BuildCache[ForwardSolver] = BuildCache()
_LENGTH_SOLVERS: BuildCache[ForwardSolver | None] = BuildCache()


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


def length_solver_for(
    robot: Any, rung: str, reference_length: float
) -> tuple[ForwardSolver, NDArray[np.float64]]:
    """A forward solver of ``robot``'s design that serves every length, and what ``robot``
    appends to the parameter vector p of a scene (the default method, built once, cached).

    A design whose model takes its length as a parameter (the rods,
    :meth:`~magchain.designs.registry.RobotDesign.length_model`) gets that model, built for
    the robot at straight reach ``reference_length`` (m; its energy unit is that robot's), and
    its length appended to p. Any other (a ball chain, whose sphere count is its length) gets
    :func:`solver_for` ``(robot, rung)`` and nothing appended.
    """
    design = design_of(robot)
    reference = design.at_length(robot, reference_length)
    if reference is not None:

        def build() -> ForwardSolver | None:
            model = design.length_model(reference, rung)
            return None if model is None else make_method(DEFAULT_METHOD, model)

        solver = _LENGTH_SOLVERS.get((reference, rung), build)
        if solver is not None:
            return solver, design.length_parameters(robot)
    return solver_for(robot, rung), np.zeros(0)
