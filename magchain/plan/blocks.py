"""Cached building blocks of the planner: sensitivities, path-step solvers, the pose-step QP,
and pose geometry (tangent basis, interpolation)."""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..cache import BuildCache
from ..solve.continuation import slerp
from ..solve.fastcall import NamedCall
from ..solve.forward import ForwardSolver
from ..solve.sensitivity import KKTSensitivity
from .problem import Pose

__all__ = [
    "STEP_MAX_ITER",
    "interpolate_pose",
    "qp_for",
    "sensitivity_for",
    "step_solver_for",
    "tangent_basis",
]

_SENSITIVITIES: BuildCache[KKTSensitivity] = BuildCache()
_QPS: BuildCache[NamedCall] = BuildCache()
_STEP_SOLVERS: BuildCache[ForwardSolver] = BuildCache()


def sensitivity_for(model: Any) -> KKTSensitivity:
    """The equilibrium sensitivities of ``model`` (built once per model)."""
    return _SENSITIVITIES.of(model, lambda: KKTSensitivity(model))


STEP_MAX_ITER = 40
"""IPOPT iteration limit of a path step's solve: a step that needs more is not continuous."""


def step_solver_for(solver: ForwardSolver) -> ForwardSolver:
    """``solver`` with the iteration limit of path steps (built once per solver)."""

    def build() -> ForwardSolver:
        if solver.options.max_iter > STEP_MAX_ITER:
            return solver.with_options(max_iter=STEP_MAX_ITER)
        return solver

    return _STEP_SOLVERS.of(solver, build)


def qp_for(n: int) -> NamedCall:
    """A dense 5-variable QP solver with n + 3(n − 1) constraint rows (daqp), called by
    keyword (:class:`~magchain.solve.fastcall.NamedCall`: the inputs straight into its
    buffers; its ``stats()`` those of the last call)."""
    rows = n + 3 * (n - 1)

    def build() -> NamedCall:
        qp = ca.conic(
            "pose_step",
            "daqp",
            {"h": ca.Sparsity.dense(5, 5), "a": ca.Sparsity.dense(rows, 5)},
            {"error_on_fail": False},
        )
        return NamedCall(qp)

    return _QPS.get(n, build)


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """a × b of two 3-vectors: ``np.cross``'s products and differences (the same bits),
    without its broadcasting machinery, which costs more than the arithmetic."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def tangent_basis(u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors orthogonal to the unit vector ``u`` and to each other."""
    a = np.eye(3)[int(np.argmin(np.abs(u)))]
    e1 = _cross(u, a)
    e1 /= np.linalg.norm(e1)
    return e1, _cross(u, e1)


def interpolate_pose(a: Pose, b: Pose, s: float) -> Pose:
    """The pose a fraction ``s`` from ``a`` to ``b``: centre linear, direction great circle."""
    u = slerp(a.direction, b.direction, s)
    return Pose((1.0 - s) * a.position + s * b.position, u / np.linalg.norm(u))
