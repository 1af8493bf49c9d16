"""``workspace``: the paper's workspace of one or more designs (:func:`workspace`), and its
result."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

from .api import _JsonResult
from .errors import InputError
from .scene import Scene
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

__all__ = ["WorkspaceResult", "workspace"]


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
