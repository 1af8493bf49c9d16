"""Solve a whole scene: pick the model rung, run its steps by continuation; its JSON."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..results import Equilibrium, equilibrium_json
from ..scene import Scene
from ..solve.continuation import ContinuationOptions
from ..solve.forward import SolverOptions
from .fidelity import solve_with_fidelity

__all__ = ["SceneResult", "scene_json", "solve_scene"]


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
        (:class:`magchain.scenes.fidelity.ModelChoice`).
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
    """The JSON object of ``magchain solve`` (docs/json.md)."""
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
