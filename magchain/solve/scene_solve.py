"""Solve a whole scene: pick the model, reuse a cached solver, run its steps by continuation."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..fidelity import solve_with_fidelity
from ..models.factory import build_model
from ..results import Equilibrium, equilibrium_json
from ..scene import Scene
from .continuation import ContinuationOptions
from .forward import ForwardSolver, SolverOptions
from .methods import DEFAULT_METHOD, check_method, make_method

__all__ = ["SceneResult", "scene_json", "solve_scene", "solver_for"]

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


@dataclass(frozen=True)
class SceneResult:
    """Every step's equilibrium of a scene, and which model rung produced them.

    Attributes
    ----------
    scene : Scene
    steps : tuple of Equilibrium
    model : dict
        ``{"name": rung, "estimated_error": m, ...}``: the rung solved and its estimated largest
        sphere position error in m against the exact-field, all-pairs reference
        (:class:`magchain.fidelity.ModelChoice`).
    """

    scene: Scene
    steps: tuple[Equilibrium, ...]
    model: dict[str, Any] = field(default_factory=lambda: {"name": "full", "estimated_error": 0.0})

    @property
    def success(self) -> bool:
        """Every step converged."""
        return all(s.success for s in self.steps)


def solve_scene(
    scene: Scene,
    options: SolverOptions | None = None,
    continuation: ContinuationOptions | None = None,
) -> SceneResult:
    """Solve every step of ``scene`` in order, each from the previous shape (inside its lumen,
    when it has one: :mod:`magchain.lumen.scene_solve`)."""
    if scene.lumen is not None:
        from ..lumen.scene_solve import solve_in_lumen  # it builds on this module's layer

        steps, choice = solve_in_lumen(scene, options=options, continuation=continuation)
        return SceneResult(scene, tuple(steps), choice.json())
    steps, choice = solve_with_fidelity(scene, options=options, continuation=continuation)
    return SceneResult(scene, tuple(steps), choice.json())


def scene_json(result: SceneResult) -> dict[str, Any]:
    """The JSON object of ``magchain solve`` (CONTRACT.md)."""
    steps = []
    for env, eq in zip(result.scene.steps, result.steps, strict=True):
        item = equilibrium_json(eq)
        if env.label:
            item["label"] = env.label
        steps.append(item)
    return {
        "scene": result.scene.name,
        "design": result.scene.robot.design,
        "model": result.model,
        "steps": steps,
    }
