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
from matplotlib.patches import Circle
from numpy.typing import NDArray

from ..results import Equilibrium
from ..scene import Environment, Scene

__all__ = ["VIEWS", "band", "draw_robot", "draw_source_arrow", "draw_steps", "solve_figure"]

VIEWS = {"side": (0, 2, "x (mm)", "z (mm)"), "top": (0, 1, "x (mm)", "y (mm)")}
"""View name -> (horizontal axis, vertical axis, labels)."""

SKIN = "#9ec5e8"
SPHERE = "#7d7d7d"


def _radius(robot: Any) -> tuple[float, float]:
    """Drawn sphere radius and skin outer radius of a robot, in m."""
    if robot.design == "ball_chain":
        r = 0.5 * robot.sphere_diameter
        return r, r + robot.skin_thickness
    r = 0.5 * robot.outer_diameter
    return 0.0, r


def _outline(pts: NDArray[np.float64], radius: float) -> tuple[NDArray, NDArray]:
    """The two offset curves of a planar polyline at ``radius`` (same units)."""
    tang = np.gradient(pts, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-15)
    normal = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    return pts + radius * normal, pts - radius * normal


def band(pts: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """The closed outline (k, 2) of a planar polyline thickened to ``radius`` on either side."""
    a, b = _outline(pts, radius)
    return np.vstack([a, b[::-1]])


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
    pts = 1e3 * eq.positions[:, [i, j]]
    r_sphere, r_skin = (1e3 * v for v in _radius(robot))
    skin_color = SKIN if color is None else color
    if robot.design == "ball_chain":
        if robot.skin_thickness > 0.0:
            centre = np.vstack([pts, 1e3 * eq.tip[[i, j]]])
            a, b = _outline(centre, r_skin)
            ax.plot(a[:, 0], a[:, 1], color=skin_color, lw=0.8, alpha=alpha)
            ax.plot(b[:, 0], b[:, 1], color=skin_color, lw=0.8, alpha=alpha)
        for k, c in enumerate(pts):
            ax.add_patch(
                Circle(
                    c,
                    r_sphere,
                    facecolor=SPHERE if color is None else color,
                    edgecolor="k",
                    lw=0.4,
                    alpha=0.6 * alpha,
                    label=label if k == 0 else None,
                )
            )
        if arrows:
            d = eq.dipoles[:, [i, j]] * r_sphere * 0.9
            ax.quiver(
                pts[:, 0] - 0.5 * d[:, 0],
                pts[:, 1] - 0.5 * d[:, 1],
                d[:, 0],
                d[:, 1],
                angles="xy",
                scale_units="xy",
                scale=1,
                width=0.004,
                color="crimson",
                alpha=alpha,
            )
    else:
        ax.fill(
            *band(pts, r_skin).T,
            color=skin_color,
            alpha=0.5 * alpha,
            lw=0,
            label=label,
        )
        ax.plot(pts[:, 0], pts[:, 1], color="k" if color is None else color, lw=0.8, alpha=alpha)
        magnet_nodes = getattr(robot, "magnet_nodes", 0)
        if magnet_nodes:
            seg = pts[-magnet_nodes - 1 :]
            ax.plot(seg[:, 0], seg[:, 1], color="crimson", lw=3, alpha=alpha)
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
