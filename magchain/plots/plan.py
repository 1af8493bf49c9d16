"""Figures of planned magnet poses. Functions take plan results (and an Axes) and draw; none solves.

Lengths are drawn in mm, to scale (equal aspect). The magnet is drawn as the outline of its
cylinder projected on the view plane (a rectangle whose long side follows the projected axis),
with an arrow along its dipole.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from ..results import Equilibrium
from ..scene import Magnet, Scene
from .scene import VIEWS, draw_robot

__all__ = [
    "draw_chain",
    "draw_magnet",
    "draw_overview",
    "draw_targets",
    "magnet_outline",
    "plan_figure",
]

MAGNET = "#c0504d"
PATH = "#4f81bd"
TARGET = "#2ca02c"


def magnet_outline(
    magnet: Magnet, position: Any, direction: Any, view: str = "side"
) -> tuple[np.ndarray, np.ndarray]:
    """The projected outline of a cylinder magnet and its axis direction in a view (mm).

    Parameters
    ----------
    magnet : Magnet
        Its ``diameter`` and ``length`` (m) are used.
    position, direction : array-like, shape (3,)
        Centre (m) and unit dipole (axis) direction.
    view : str
        ``"side"`` (x-z) or ``"top"`` (x-y).

    Returns
    -------
    corners : ndarray, shape (4, 2)
        Rectangle corners in mm: the projected axis length L·|a| + D·√(1 − |a|²) (a: the axis'
        projection) along the projected axis, the diameter D across it.
    axis : ndarray, shape (2,)
        Unit projected axis (the view's first axis when the magnet looks end-on).
    """
    i, j, _, _ = VIEWS[view]
    u = np.asarray(direction, dtype=float)
    a = u[[i, j]]
    na = float(np.linalg.norm(a))
    axis = a / na if na > 1e-9 else np.array([1.0, 0.0])
    along = magnet.length * na + magnet.diameter * np.sqrt(max(0.0, 1.0 - na * na))
    half_l, half_d = 0.5e3 * along, 0.5e3 * magnet.diameter
    normal = np.array([-axis[1], axis[0]])
    c = 1e3 * np.asarray(position, dtype=float)[[i, j]]
    corners = np.array(
        [
            c + half_l * axis + half_d * normal,
            c - half_l * axis + half_d * normal,
            c - half_l * axis - half_d * normal,
            c + half_l * axis - half_d * normal,
        ]
    )
    return corners, (a / na if na > 1e-9 else np.zeros(2))


def draw_magnet(
    ax: Axes,
    magnet: Magnet,
    position: Any,
    direction: Any,
    view: str = "side",
    *,
    alpha: float = 1.0,
    label: str | None = None,
) -> None:
    """Draw the magnet to scale (projected outline) with an arrow along its dipole (mm)."""
    corners, axis = magnet_outline(magnet, position, direction, view)
    ax.add_patch(
        Polygon(corners, closed=True, facecolor=MAGNET, edgecolor="k", lw=0.6, alpha=0.35 * alpha)
    )
    i, j, _, _ = VIEWS[view]
    c = 1e3 * np.asarray(position, dtype=float)[[i, j]]
    arrow = 0.45e3 * magnet.length * axis
    if np.linalg.norm(arrow) > 0.0:
        ax.annotate(
            "",
            xy=c + arrow,
            xytext=c - arrow,
            arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.0, "alpha": alpha},
        )
    else:  # dipole normal to the view plane
        ax.plot(*c, "o", ms=3, color="k", alpha=alpha)
    if label:
        ax.plot([], [], "s", color=MAGNET, alpha=0.5, label=label)


def draw_targets(
    ax: Axes, targets: np.ndarray, tips: np.ndarray | None = None, view: str = "side"
) -> None:
    """Targets (crosses, joined when there are several) and reached tips (dots), in mm."""
    i, j, _, _ = VIEWS[view]
    t = 1e3 * np.atleast_2d(targets)[:, [i, j]]
    if len(t) > 1:
        ax.plot(t[:, 0], t[:, 1], "-", color=TARGET, lw=0.8, alpha=0.7)
    ax.plot(t[:, 0], t[:, 1], "x", color=TARGET, ms=7, mew=1.5, label="target")
    if tips is not None:
        p = 1e3 * np.atleast_2d(tips)[:, [i, j]]
        ax.plot(p[:, 0], p[:, 1], ".", color="k", ms=4, label="tip reached")


def _path_points(results: Sequence[Any]) -> np.ndarray:
    pts = [q.position for r in results for q in r.path]
    return 1e3 * np.asarray(pts)


def draw_overview(
    ax: Axes,
    scene: Scene,
    results: Sequence[Any],
    start: Equilibrium | None = None,
    view: str = "side",
) -> None:
    """The magnet at its start and planned poses (to scale), the path of its centre, the chain
    before (faint) and after, and the targets, in one view (mm)."""
    magnet = scene.steps[0].magnet
    final = results[-1]
    first = results[0].path[0]
    i, j, _, _ = VIEWS[view]
    draw_magnet(
        ax, magnet, first.position, first.direction, view, alpha=0.4, label="magnet at start"
    )
    draw_magnet(ax, magnet, final.pose.position, final.pose.direction, view, label="magnet planned")
    pts = _path_points(results)
    ax.plot(pts[:, i], pts[:, j], ".-", color=PATH, lw=0.8, ms=2, label="magnet path (centre)")
    if start is not None:
        draw_robot(ax, start, scene.robot, view, arrows=False, alpha=0.3)
    draw_robot(ax, final.equilibrium, scene.robot, view, arrows=False)
    draw_targets(ax, np.array([r.target for r in results]), None, view)
    ax.set_title(f"{view} view: magnet and its path")
    ax.autoscale_view()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def draw_chain(
    ax: Axes,
    scene: Scene,
    results: Sequence[Any],
    start: Equilibrium | None = None,
    view: str = "side",
) -> None:
    """The chain close up: before planning (grey), at each earlier target (faint), at the last
    one, with the targets and the tips reached, in one view (mm)."""
    if start is not None:
        draw_robot(ax, start, scene.robot, view, color="0.6", arrows=False, alpha=0.5)
    for r in results[:-1]:
        draw_robot(ax, r.equilibrium, scene.robot, view, arrows=False, alpha=0.25)
    draw_robot(ax, results[-1].equilibrium, scene.robot, view)
    targets = np.array([r.target for r in results])
    draw_targets(ax, targets, np.array([r.tip for r in results]), view)
    ax.set_title(f"{view} view: chain")
    ax.autoscale_view()
    ax.grid(alpha=0.3)


def plan_figure(
    scene: Scene,
    results: Sequence[Any],
    start: Equilibrium | None = None,
    *,
    title: str | None = None,
) -> Figure:
    """Overview (side view, magnet to scale and its path), and the chain close up (side, top).

    Parameters
    ----------
    scene : Scene
        The robot and the magnet (its size) come from here.
    results : sequence of TargetPlan
        One per target, in order (a trajectory) or a single plan.
    start : Equilibrium or None
        The chain before planning (drawn faint).
    """
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.6), constrained_layout=True)
    draw_overview(axes[0], scene, results, start, "side")
    for ax, view in zip(axes[1:], ("side", "top"), strict=True):
        draw_chain(ax, scene, results, start, view)
    axes[1].legend(fontsize=7, loc="best")
    final = results[-1]
    reached = sum(r.reached for r in results)
    worst = max(r.tip_error for r in results)
    what = (
        f"{final.status}, tip error {1e3 * final.tip_error:.3f} mm"
        if len(results) == 1
        else f"{reached}/{len(results)} targets reached, worst tip error {1e3 * worst:.3f} mm"
    )
    fig.suptitle(title or f"{scene.name}: {what} ({final.method})")
    return fig
