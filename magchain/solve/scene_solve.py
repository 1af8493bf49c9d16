"""Solve a whole scene: pick the model, reuse a cached solver, run its steps by continuation."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..models.base import pack_params
from ..models.factory import build_model
from ..results import Equilibrium, equilibrium_json
from ..scene import Scene
from .continuation import ContinuationOptions, solve_path
from .forward import ForwardSolver, SolverOptions

__all__ = ["SceneResult", "scene_json", "solve_scene", "solver_for"]

_SOLVERS: dict[tuple[Any, str, SolverOptions], ForwardSolver] = {}


def solver_for(
    robot: Any, rung: str = "full", options: SolverOptions | None = None
) -> ForwardSolver:
    """The forward solver of ``robot`` at model rung ``rung``, built on first use and cached."""
    opts = options or SolverOptions()
    key = (robot, rung, opts)
    if key not in _SOLVERS:
        _SOLVERS[key] = ForwardSolver(build_model(robot, rung), opts)
    return _SOLVERS[key]


@dataclass(frozen=True)
class SceneResult:
    """Every step's equilibrium of a scene, and which model rung produced them.

    Attributes
    ----------
    scene : Scene
    steps : tuple of Equilibrium
    model : dict
        ``{"name": rung, "estimated_error": m}``: the rung solved and its estimated largest
        position error in m (0 for the full model).
    """

    scene: Scene
    steps: tuple[Equilibrium, ...]
    model: dict[str, Any] = field(default_factory=lambda: {"name": "full", "estimated_error": 0.0})

    @property
    def success(self) -> bool:
        """Every step converged."""
        return all(s.success for s in self.steps)


def choose_rung(scene: Scene) -> tuple[str, float | None]:
    """The model rung for ``scene`` and its estimated error in m (``[model]`` table)."""
    fidelity = scene.model.fidelity
    if fidelity in ("full", "auto"):
        return "full", 0.0
    return fidelity, None


def solve_scene(
    scene: Scene,
    options: SolverOptions | None = None,
    continuation: ContinuationOptions | None = None,
) -> SceneResult:
    """Solve every step of ``scene`` in order, each from the previous shape."""
    rung, estimate = choose_rung(scene)
    solver = solver_for(scene.robot, rung, options)
    params = [pack_params(scene.base, env) for env in scene.steps]
    steps = solve_path(solver, params, continuation)
    return SceneResult(scene, tuple(steps), {"name": rung, "estimated_error": estimate})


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
