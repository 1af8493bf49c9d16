"""Figures. Every function takes results (and an Axes) and draws; none of them solves.

Lengths are drawn in mm, to scale (equal aspect).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..designs.registry import design_of
from ..results import Equilibrium
from ..scene import Environment, Scene

__all__ = ["VIEWS", "draw_robot", "draw_source_arrow", "draw_steps", "solve_figure"]

VIEWS = {"side": (0, 2, "x (mm)", "z (mm)"), "top": (0, 1, "x (mm)", "y (mm)")}
"""View name -> (horizontal axis, vertical axis, labels)."""


def draw_robot(
    ax: Axes,
    eq: Equilibrium,
    robot: Any,
    view: str = "side",
    *,
    color: str | None = None,
    arrows: bool = True,
    alpha: float = 1.0,
    label: str | None = None,
) -> None:
    """Draw one equilibrium in a view (``"side"``: x-z, ``"top"``: x-y), in mm, to scale."""
    i, j, xl, yl = VIEWS[view]
    design_of(robot).draw(
        ax, eq, robot, (i, j), color=color, arrows=arrows, alpha=alpha, label=label
    )
    ax.plot(*(1e3 * eq.tip[[i, j]]), "o", ms=2.5, color="k", alpha=alpha)
    ax.set_aspect("equal")
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)


def draw_source_arrow(ax: Axes, env: Environment, eq: Equilibrium, view: str = "side") -> None:
    """An arrow in the corner of ``ax`` along the external field at the base, labelled."""
    from ..physics.dipole import dipole_field

    i, j, _, _ = VIEWS[view]
    b = env.field_vector.copy()
    if env.magnet is not None:
        b = b + dipole_field(
            eq.positions[0] - np.asarray(env.magnet.position), env.magnet.moment_vector
        )
    mag = float(np.linalg.norm(b))
    if mag == 0.0:
        return
    v = b[[i, j]] / mag
    x0, y0 = 0.12, 0.85
    ax.annotate(
        "",
        xy=(x0 + 0.08 * v[0], y0 + 0.08 * v[1]),
        xytext=(x0, y0),
        xycoords="axes fraction",
        arrowprops={"arrowstyle": "->", "color": "navy"},
    )
    text = f"B at base {1e3 * mag:.2f} mT"
    if env.magnet is not None:
        md = np.asarray(env.magnet.direction)[[i, j]]
        text += f"\nmagnet dipole ({md[0]:+.2f}, {md[1]:+.2f})"
    ax.text(x0 + 0.1, y0, text, transform=ax.transAxes, fontsize=7, color="navy", va="center")


def draw_steps(ax: Axes, scene: Scene, steps: Sequence[Equilibrium], view: str = "side") -> None:
    """Every step of a solved scene in one view (``"side"``: x-z, ``"top"``: x-y), overlaid
    (coloured by step when there are several), with the external field at the base of the last
    step."""
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(steps), 1)))
    for k, (env, eq) in enumerate(zip(scene.steps, steps, strict=True)):
        lab = env.label or (f"step {k + 1}" if len(steps) > 1 else None)
        if not eq.success:
            lab = f"{lab or 'step'} (not converged)"
        elif not eq.stable:
            lab = f"{lab or 'step'} (unstable)"
        draw_robot(
            ax, eq, scene.robot, view, color=colors[k] if len(steps) > 1 else None, label=lab
        )
    draw_source_arrow(ax, scene.steps[-1], steps[-1], view)
    ax.set_title(f"{view} view")
    ax.autoscale_view()
    ax.grid(alpha=0.3)


def solve_figure(scene: Scene, steps: Sequence[Equilibrium], *, title: str | None = None) -> Figure:
    """Side (x-z) and top (x-y) views of every step of a solved scene, overlaid."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), constrained_layout=True)
    for ax, view in zip(axes, ("side", "top"), strict=True):
        draw_steps(ax, scene, steps, view)
    if len(steps) > 1 or steps[0].success is False:
        axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title or scene.name)
    return fig
