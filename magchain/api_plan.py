"""``plan``: the magnet pose that brings the tip to a target (:func:`plan`), and its result."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .api import _ModelWarnings, _view
from .scene import Scene
from .scenes.plan import ScenePlan, plan_scene, scene_plan_json

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["PlanResult", "plan"]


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
