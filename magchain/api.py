"""The public functions of magchain and their results: solve a scene here; plan the magnet
(:mod:`magchain.api_plan`) and compute a workspace (:mod:`magchain.api_workspace`) in modules
of their own, so that solving imports neither the planners nor the workspace study (``plan``,
``PlanResult``, ``workspace`` and ``WorkspaceResult`` are still found here, on first use).

Every result keeps its numbers as numpy arrays in SI units and offers ``to_dict()`` (the JSON
object of the matching command), ``to_json()`` (its text, the same bytes the command writes
with ``--out``) and ``plot(ax=None)`` (a matplotlib Figure; matplotlib is imported only there).
Import these names from :mod:`magchain` (``import magchain as mc; mc.solve(scene)``).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .errors import InputError
from .outputs import json_text
from .scene import Scene
from .scenes.solve import SceneResult, scene_json, solve_scene
from .solve.continuation import ContinuationOptions

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["SolveResult", "solve"]

_ELSEWHERE = {
    "plan": "api_plan",
    "PlanResult": "api_plan",
    "workspace": "api_workspace",
    "WorkspaceResult": "api_workspace",
}
"""Public names of this module defined in another, imported on first use (PEP 562)."""


def __getattr__(name: str) -> object:
    module = _ELSEWHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f".{module}", __package__), name)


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


def solve(scene: Scene, *, fidelity: str | None = None, eigenvalues: bool = True) -> SolveResult:
    """Solve every step of ``scene`` in order, each from the previous shape.

    Parameters
    ----------
    scene : Scene
        Built in code or read by :func:`magchain.load_scene`.
    fidelity : str or None
        The model rung (``"full"``, ``"auto"``, ``"exact"``, ``"k4"``, ...); None: the
        scene's ``model.fidelity``.
    eigenvalues : bool
        Compute each step's smallest reduced-Hessian eigenvalue (``min_eigenvalue``). False,
        for a study that needs only the stability verdicts: a step after the first may keep
        the verdict of a cheaper proof of stability and ``min_eigenvalue`` NaN (null in the
        JSON); its shape is the same. With the default method compiled, a continuation step
        then takes about a third of the time (``bench/forward.md``).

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
    continuation = None if eigenvalues else ContinuationOptions(eigenvalue=False)
    result = solve_scene(scene, continuation=continuation)
    return SolveResult(result.scene, result.steps, result.model)
