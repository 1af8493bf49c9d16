"""Plan the magnet for a whole scene: the planner its ``[model] fidelity`` asks for, one target
or a trajectory of targets, and the JSON of ``magchain plan``.

Both planners (:class:`~magchain.plan.planner.Planner` on the dipole model, and
:class:`~magchain.plan.exact.ExactFieldPlanner` realizing its plans on the exact field) return
:class:`~magchain.plan.problem.TargetPlan` results, so nothing here depends on which one ran.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..designs.registry import design_of
from ..errors import InputError
from ..physics.cylinder import DIPOLE_ERROR_LIMIT
from ..plan.exact import ExactFieldPlanner
from ..plan.output import plan_json, trajectory_json, trajectory_status
from ..plan.planner import Planner
from ..plan.problem import DEFAULT_METHOD, PlanConstraints, PlanOptions, TargetPlan
from ..results import Equilibrium
from ..scene import Scene
from .fidelity import dipole_range
from .ladder import rung_solver
from .solvers import solver_for

__all__ = ["PLAN_FIDELITIES", "ScenePlan", "plan_scene", "planner_for", "scene_plan_json"]

PLAN_FIDELITIES = ("full", "exact", "auto")
"""``[model] fidelity`` values planning supports: the dipole model, or (``exact``, ``auto``)
planning on it with the realized shape on the exact field (:mod:`magchain.plan.exact`)."""


def planner_for(scene: Scene, method: str | None = None) -> Planner | ExactFieldPlanner:
    """The planner of ``scene``: on the dipole model (``fidelity = "full"``), or realizing on
    the exact field (``"exact"``, ``"auto"``); ``method`` overrides ``[plan] method``.

    Raises :class:`InputError` naming the scene key when the scene cannot be planned.
    """
    env = scene.steps[0]
    if env.magnet is None:
        raise InputError("magnet", "planning needs a [magnet] table (the magnet to move)")
    if not design_of(scene.robot).plannable:
        raise InputError("robot.design", "planning is implemented for ball chains only")
    requested = scene.model.fidelity
    if requested not in PLAN_FIDELITIES:
        raise InputError(
            "model.fidelity",
            f"planning supports {', '.join(map(repr, PLAN_FIDELITIES))} (the dipole model, or "
            f"planning on it with the shape realized on the exact field); instead received "
            f"{requested!r}",
        )
    settings = scene.plan
    opts: dict[str, Any] = {"method": method or settings.method or DEFAULT_METHOD}
    if settings.regularization is not None:
        opts["regularization"] = settings.regularization
    planner = Planner(
        solver_for(scene.robot, "full"),
        scene.base,
        env,
        PlanConstraints.from_settings(settings, env.magnet),
        PlanOptions(**opts),
    )
    if requested == "full":
        return planner
    shape = (env.magnet.diameter, env.magnet.length)
    return ExactFieldPlanner(planner, rung_solver(scene.robot, "exact", magnet=shape))


@dataclass(frozen=True)
class ScenePlan:
    """A scene's magnet planned for one target or a trajectory of targets.

    Attributes
    ----------
    scene : Scene
    plans : tuple of TargetPlan
        One per target, in order; each planned from the previous one's pose and shape.
    start : Equilibrium
        The chain at the scene's starting magnet pose, before planning.
    model : dict
        The JSON's ``"model"`` object: the field the shapes were realized on (``"name"``), the
        dipole model's largest relative field error at them, warnings, corrections.
    trajectory : bool
        Planned as a trajectory (``targets``), whose JSON lists the plans; else one target.
    """

    scene: Scene
    plans: tuple[TargetPlan, ...]
    start: Equilibrium
    model: dict[str, Any]
    trajectory: bool = False

    @property
    def status(self) -> str:
        """``"reached"`` (every target), ``"unreachable"`` or ``"failed"`` (any target)."""
        return trajectory_status(self.plans)

    @property
    def reached(self) -> bool:
        """Every target was reached."""
        return all(p.reached for p in self.plans)


def _model_json(scene: Scene, plans: Sequence[TargetPlan]) -> dict[str, Any]:
    """The ``"model"`` object of the plan JSON: which field the realized shapes used, and the
    dipole model's largest relative field error at them."""
    mag = scene.steps[0].magnet
    worst = 0.0
    for r in plans:
        if r.equilibrium.success:
            at_pose = mag.moved(r.pose.position, r.pose.direction)
            worst = max(worst, dipole_range(at_pose, r.equilibrium.positions)[0])
    exact = any(r.corrections is not None for r in plans)
    warnings = []
    if not exact and worst > DIPOLE_ERROR_LIMIT:
        warnings.append(
            f"the dipole model of the magnet is off by {100 * worst:.1f} % at the chain "
            f'(> {100 * DIPOLE_ERROR_LIMIT:.0f} %; use fidelity = "auto" or "exact")'
        )
    out: dict[str, Any] = {
        "name": "exact" if exact else "full",
        "planning_model": "full",
        "requested": scene.model.fidelity,
        "dipole_error": worst,
        "warnings": warnings,
    }
    if exact:
        out["corrections"] = [r.corrections for r in plans]
    return out


def _targets(scene: Scene, target: Any, targets: Any) -> tuple[list[NDArray[np.float64]], bool]:
    """The targets to plan (m) and whether they are a trajectory."""
    if target is not None and targets is not None:
        raise InputError("targets", "give target or targets, not both")
    if targets is not None:
        arr = np.asarray(targets, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
            raise InputError(
                "targets", f"must have shape (k >= 1, 3) in m; instead received {arr.shape}"
            )
        return list(arr), True
    if target is None:
        if scene.plan.target is None:
            raise InputError("plan.target", "missing: give a target or a [plan] target")
        target = scene.plan.target
    return [target], False


def plan_scene(
    scene: Scene,
    target: Sequence[float] | NDArray[np.float64] | None = None,
    targets: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    method: str | None = None,
) -> ScenePlan:
    """Plan the magnet pose that brings the tip of the scene's robot to ``target`` (or to each
    of ``targets`` in turn), from the scene's magnet pose; None: the ``[plan]`` target."""
    aims, trajectory = _targets(scene, target, targets)
    planner = planner_for(scene, method)
    start = planner.start_state()
    if trajectory:
        plans = planner.plan_trajectory(aims, start)
    else:
        plans = [planner.plan(aims[0], start)]
    return ScenePlan(scene, tuple(plans), start.equilibrium, _model_json(scene, plans), trajectory)


def scene_plan_json(result: ScenePlan) -> dict[str, Any]:
    """The JSON object of ``magchain plan`` (one target) or ``magchain plan --targets``."""
    if result.trajectory:
        out = trajectory_json(result.plans, result.scene.name)
    else:
        out = {**plan_json(result.plans[0]), "scene": result.scene.name}
    out["model"] = result.model
    return out
