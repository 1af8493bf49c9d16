"""The public functions of magchain and their results: solve a scene, plan the magnet, compute
a workspace.

Every result keeps its numbers as numpy arrays in SI units and offers ``to_dict()`` (the JSON
object of the matching command), ``to_json()`` (its text, the same bytes the command writes
with ``--out``) and ``plot(ax=None)`` (a matplotlib Figure; matplotlib is imported only there).
Import these names from :mod:`magchain` (``import magchain as mc; mc.solve(scene)``).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .outputs import json_text
from .scene import Scene
from .scenes.plan import ScenePlan, plan_scene, scene_plan_json
from .scenes.solve import SceneResult, scene_json, solve_scene
from .workspace import (
    StudyResult,
    WorkspaceStudy,
    design_study,
    run_workspace,
    study_from_scene,
    summary_table,
    workspace_json,
    workspace_tasks,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PlanResult", "SolveResult", "WorkspaceResult", "plan", "solve", "workspace"]

VIEWS = ("side", "top")
"""Views ``plot(ax=...)`` draws into one Axes: ``"side"`` (x-z) or ``"top"`` (x-y), in mm."""


def _view(view: str) -> str:
    if view not in VIEWS:
        raise InputError("view", f"must be one of {', '.join(VIEWS)}; instead received {view!r}")
    return view


class _JsonResult:
    """What every public result shares: its JSON text is its ``to_dict()``, byte for byte the
    CLI's ``--out``; results with a model record also carry its warnings."""

    def to_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def to_json(self) -> str:
        """The JSON text the command's ``--out`` writes, byte for byte."""
        return json_text(self.to_dict())


class _ModelWarnings(_JsonResult):
    model: dict[str, Any]

    @property
    def warnings(self) -> list[str]:
        """What the model cannot vouch for (e.g. the magnet's dipole model out of its range)."""
        return list(self.model.get("warnings", []))


@dataclass(frozen=True)
class SolveResult(_ModelWarnings, SceneResult):
    """The solved scene (:func:`solve`): every step's equilibrium, in the order of the steps.

    Attributes
    ----------
    scene : Scene
        The scene solved.
    steps : tuple of Equilibrium
        One per step of the scene: ``positions`` (n, 3) m, ``dipoles`` (n, 3), ``tip`` (3,) m,
        ``energy`` (J by term), ``success``, ``stable``, ``status``, ...
    model : dict
        The model rung solved and its estimated largest sphere position error in m
        (``{"name", "estimated_error", ...}``), as in the JSON.
    """

    @property
    def tips(self) -> NDArray[np.float64]:
        """Every step's tip in m, shape (steps, 3)."""
        return np.array([eq.tip for eq in self.steps])

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``magchain solve``."""
        return scene_json(self)

    def plot(self, ax: Axes | None = None, *, view: str = "side") -> Figure:
        """Draw the steps' shapes to scale in mm.

        Parameters
        ----------
        ax : matplotlib Axes or None
            None: a new figure with the side (x-z) and top (x-y) views, as ``magchain solve
            --plot`` draws it. Else the one ``view`` is drawn into ``ax``.
        view : str
            ``"side"`` or ``"top"`` (only with ``ax``).

        Returns
        -------
        matplotlib.figure.Figure
            The new figure, or the one holding ``ax``.
        """
        from .plots.scene import draw_steps, solve_figure

        if ax is None:
            return solve_figure(self.scene, self.steps)
        draw_steps(ax, self.scene, self.steps, _view(view))
        if len(self.steps) > 1:
            ax.legend(fontsize=7, loc="best")
        return ax.figure


def solve(scene: Scene, *, fidelity: str | None = None) -> SolveResult:
    """Solve every step of ``scene`` in order, each from the previous shape.

    Parameters
    ----------
    scene : Scene
        Built in code or read by :func:`magchain.load_scene`.
    fidelity : str or None
        The model rung (``"full"``, ``"auto"``, ``"exact"``, ``"k4"``, ...); None: the
        scene's ``model.fidelity``.

    Returns
    -------
    SolveResult
        A step that did not converge is data (``success`` False, its solver ``status``), not an
        exception.

    Raises
    ------
    InputError
        The rung is unknown or does not fit the robot (key ``model.fidelity``).
    """
    if fidelity is not None:
        try:
            scene = replace(scene, model=replace(scene.model, fidelity=fidelity))
        except InputError as err:
            raise err.within("model") from None
    result = solve_scene(scene)
    return SolveResult(result.scene, result.steps, result.model)


@dataclass(frozen=True)
class PlanResult(_ModelWarnings, ScenePlan):
    """The magnet planned for a scene (:func:`plan`): one target, or a trajectory of targets.

    Attributes
    ----------
    scene : Scene
    plans : tuple of TargetPlan
        One per target, in order, whichever planner ran (dipole model, or realized on the
        exact field): ``status``, ``target`` and ``tip`` (3,) m, ``tip_error`` m, ``pose``
        (the magnet's ``position`` m and unit ``direction``), ``path`` (the poses from the
        start), ``equilibrium`` (the shape reached), ``stable``, ``message``, ...
    start : Equilibrium
        The chain at the scene's magnet pose, before planning.
    model : dict
        The field the shapes were realized on and the dipole model's error there, as in the JSON.
    trajectory : bool
        Planned with ``targets`` (the JSON lists every plan) rather than one ``target``.
    """

    @property
    def tips(self) -> NDArray[np.float64]:
        """The tip reached for each target in m, shape (targets, 3)."""
        return np.array([p.tip for p in self.plans])

    @property
    def magnet_positions(self) -> NDArray[np.float64]:
        """The planned magnet centre for each target in m, shape (targets, 3)."""
        return np.array([p.pose.position for p in self.plans])

    @property
    def magnet_directions(self) -> NDArray[np.float64]:
        """The planned unit dipole direction of the magnet for each target, shape (targets, 3)."""
        return np.array([p.pose.direction for p in self.plans])

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``magchain plan`` (``--targets`` for a trajectory)."""
        return scene_plan_json(self)

    def plot(self, ax: Axes | None = None, *, view: str = "side") -> Figure:
        """Draw the magnet, its path, the chain and the targets to scale in mm.

        Parameters
        ----------
        ax : matplotlib Axes or None
            None: a new figure with the overview (the magnet and its path, side view) and the
            chain close up (side and top views), as ``magchain plan --plot`` draws it. Else
            the overview in ``view`` is drawn into ``ax``.
        view : str
            ``"side"`` or ``"top"`` (only with ``ax``).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plots.plan import draw_overview, plan_figure

        if ax is None:
            return plan_figure(self.scene, self.plans, self.start)
        draw_overview(ax, self.scene, self.plans, self.start, _view(view))
        return ax.figure


def plan(
    scene: Scene,
    target: Sequence[float] | NDArray[np.float64] | None = None,
    *,
    targets: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    method: str | None = None,
) -> PlanResult:
    """Plan the magnet pose that brings the tip to a target, and move the magnet there.

    The scene's ``[magnet]`` (its first step's magnet) is the magnet to move and its starting
    pose; ``scene.plan`` limits the poses (``min_distance``, a box, the tolerance) and
    ``scene.model.fidelity`` picks the field: ``"full"`` plans and realizes on the point-dipole
    model, ``"exact"`` and ``"auto"`` realize each plan on the exact field of the cylinder
    magnet and correct the aim until it is reached there.

    Parameters
    ----------
    scene : Scene
        A ball chain with a magnet.
    target : array-like, shape (3,), or None
        Tip target in m (world frame); None: ``scene.plan.target``.
    targets : array-like, shape (k, 3), or None
        A trajectory instead: the targets in m, each planned from the previous pose and shape.
    method : str or None
        ``"outer"`` or ``"kkt"``; None: ``scene.plan.method`` or ``"outer"``.

    Returns
    -------
    PlanResult
        A target out of reach is data (``status`` ``"unreachable"``), not an exception.

    Raises
    ------
    InputError
        Bad targets, a scene without a magnet or target, or a fidelity planning does not
        support; the key names what is wrong.
    """
    result = plan_scene(scene, target, targets, method)
    return PlanResult(result.scene, result.plans, result.start, result.model, result.trajectory)


@dataclass(frozen=True)
class WorkspaceResult(_JsonResult, StudyResult):
    """The paper's workspace of one or more designs (:func:`workspace`).

    Attributes
    ----------
    study : WorkspaceStudy
        The designs and the sampling (field strength, lengths, angle steps).
    designs : tuple of DesignWorkspace
        One per design, in the study's order: ``area`` m², ``volume`` m³ (of revolution about
        the robot axis), ``polygon`` (m, 2) m (the closed boundary A → B → C) and its parts
        ``a``, ``b``, ``c``, ``min_turning_radius`` m, ``converged``, ``stable``, ``sweeps``...
    time_s : float
        Wall time in s.
    executor : str
        Where the sweeps ran (``"serial"``, ``"2 local processes"``, a dask scheduler).
    """

    @property
    def areas(self) -> dict[str, float]:
        """Each design's workspace area in m², by design name."""
        return {d.key: d.area for d in self.designs}

    def summary(self) -> str:
        """A plain-text table of the headline numbers (what ``magchain workspace`` prints)."""
        return summary_table(self.to_dict())

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``magchain workspace``."""
        return workspace_json(self)

    def plot(self, ax: Axes | None = None) -> Figure:
        """Draw each design's workspace with sampled shapes against the revolute-joint bound.

        Parameters
        ----------
        ax : matplotlib Axes or None
            None: a new figure with the comparison, a close-up of the turn at the base and a
            table of the numbers, as ``magchain workspace --plot`` draws it. Else the
            comparison is drawn into ``ax``.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from .plots.workspace import draw_comparison, workspace_figure

        if ax is None:
            return workspace_figure(self)
        draw_comparison(ax, self)
        return ax.figure


def _executor_name(workers: int | None, scheduler: str | None) -> str:
    if scheduler:
        return f"dask scheduler {scheduler}"
    if workers == 0:
        return "serial"
    return f"{workers or os.cpu_count() or 1} local processes"


def workspace(
    subject: Any,
    *,
    field_strength: float | None = None,
    lengths: Sequence[float] | None = None,
    angle_step_deg: float | None = None,
    c_angle_step_deg: float | None = None,
    fidelity: str | None = None,
    workers: int | None = 0,
    scheduler: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> WorkspaceResult:
    """The paper's workspace: boundaries A, B, C, area, volume of revolution, turning radii.

    The robot is clamped at the origin along +x; a uniform field turns in the x-y plane from
    +x to −x; boundary B is the full-length tip as it turns, C the tip at 180° as the length
    shrinks.

    Parameters
    ----------
    subject : robot design, sequence of designs, Scene or WorkspaceStudy
        Designs built in code (then ``field_strength`` is required), an ordinary scene with one
        robot and a uniform field, or a study (:func:`magchain.load_workspace` reads one from a
        workspace file).
    field_strength : float or None
        |B| in T (overrides the scene's or study's).
    lengths : sequence of float or None
        Robot lengths in m, increasing; None: the study's, else the (first) design's length in
        20 steps (a ball chain sphere by sphere).
    angle_step_deg, c_angle_step_deg : float or None
        Field angle steps in degrees at full length (B) and at the shorter lengths (C).
    fidelity : str or None
        The model rung of the designs or the scene's robot; None: the scene's (designs:
        ``"full"``). A study's designs keep their own.
    workers : int or None
        Local worker processes; 0 (default): in this process; None: one per CPU (a script
        using processes needs the ``if __name__ == "__main__":`` guard).
    scheduler : str or None
        A ``dask.distributed`` scheduler address instead of local workers.
    progress : callable or None
        Called as ``progress(done, total)`` after each sweep (one design at one length).

    Returns
    -------
    WorkspaceResult
        A solve that did not converge is data (``converged`` False on its design).
    """
    from .executor import make_executor

    if isinstance(subject, WorkspaceStudy):
        if fidelity is not None:
            raise InputError("fidelity", "a study's designs have their own model rungs")
        study = subject
    elif isinstance(subject, Scene):
        scene = subject
        if fidelity is not None:
            scene = replace(scene, model=replace(scene.model, fidelity=fidelity))
        study = study_from_scene(scene)
    else:
        designs = [subject] if hasattr(subject, "design") else list(subject)
        if field_strength is None:
            raise InputError("field_strength", "missing: the workspace of designs needs |B| in T")
        study = design_study(designs, field_strength, lengths, fidelity or "full")
    changes = {
        k: v
        for k, v in (
            ("field_strength", field_strength),
            ("lengths", None if lengths is None else tuple(lengths)),
            ("angle_step_deg", angle_step_deg),
            ("c_angle_step_deg", c_angle_step_deg),
        )
        if v is not None
    }
    if changes:
        study = replace(study, settings=replace(study.settings, **changes))
    total = len(workspace_tasks(study))
    done = 0

    def finished(_sweep: Any) -> None:
        nonlocal done
        done += 1
        if progress is not None:
            progress(done, total)

    with make_executor(workers, scheduler) as executor:
        result = run_workspace(study, executor, on_done=finished)
    return WorkspaceResult(
        result.study,
        result.designs,
        result.time_s,
        _executor_name(workers, scheduler),
        result.extra,
    )
