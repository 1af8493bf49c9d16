"""Solving a scene whose robot is in a lumen: its model with walls, step by step.

The robot's model at the scene's rung (``auto`` stands for ``full``: the error estimates of
the model ladder do not know the walls) gets the lumen's walls (:func:`~magchain.lumen.walls.
with_walls`, every node but the clamped base), and the steps are solved in order by
:class:`~magchain.lumen.contact.LumenStepper`: each from the previous shape by continuation
(or from the straight robot where a step restarts), the nodes' pieces re-checked after every
solve. Every step's result carries ``extra["contacts"]``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from ..cache import BuildCache
from ..models.factory import build_model
from ..results import Equilibrium
from ..scene import Scene
from ..scenes.fidelity import ModelChoice, _dipole_check, magnet_shape, scene_params
from ..scenes.ladder import RungSolver
from ..solve.continuation import ContinuationOptions
from ..solve.forward import SolverOptions
from ..solve.methods import DEFAULT_METHOD, make_method
from .contact import LumenStepper
from .walls import node_radii, with_walls

__all__ = ["lumen_solver", "solve_in_lumen"]

WALL_OPTIONS = {"newton_active_updates": 3, "newton_subdivide": True}
"""Solver options of solves in a lumen: contacts open and close often along a path, and a Newton
step retried on the updated active set, or on half the load change, is far cheaper than IPOPT."""

_SOLVERS: BuildCache[tuple[Any, Any]] = BuildCache()


def lumen_solver(
    scene: Scene, rung: str, method: str = DEFAULT_METHOD, options: SolverOptions | None = None
) -> tuple[Any, Any]:
    """(solver, walls) of ``scene``'s robot at ``rung`` inside its lumen, built once per robot,
    lumen, rung, method and options (a sampled-field rung: a RungSolver around the method)."""
    robot, lumen = scene.robot, scene.lumen
    shape = magnet_shape(scene)

    def build() -> tuple[Any, Any]:
        model = build_model(robot, rung)
        walled = with_walls(model, lumen, node_radii(robot, model))
        walls = walled.meta["walls"]
        solver = make_method(method, walled, replace(options or SolverOptions(), **WALL_OPTIONS))
        if walls.sampled:
            solver = RungSolver(robot, solver, shape)
        return solver, walls

    return _SOLVERS.of(lumen, build, robot, rung, method, options, shape)


def solve_in_lumen(
    scene: Scene,
    method: str = DEFAULT_METHOD,
    options: SolverOptions | None = None,
    continuation: ContinuationOptions | None = None,
) -> tuple[list[Equilibrium], ModelChoice]:
    """Every step of ``scene`` (which has a lumen) and the model it was solved with."""
    requested, tol = scene.model.fidelity, scene.model.tolerance
    rung = "full" if requested == "auto" else requested
    solver, walls = lumen_solver(scene, rung, method, options)
    stepper = LumenStepper(solver, walls, continuation)
    params = scene_params(scene)
    steps: list[Equilibrium] = []
    for i, (p, restart) in enumerate(zip(params, scene.restarts, strict=True)):
        if restart:
            steps.append(stepper.first(p))
        else:
            steps.append(stepper.step(params[i - 1], steps[-1], p))
    dip, notes = _dipole_check(scene, steps, rung)
    return steps, ModelChoice(rung, requested, tol, None, dip, notes)
