"""Figures of the design comparison. Every function takes results (and an Axes) and draws.

Lengths are drawn in mm, to scale (equal aspect), x along the robot axis, y toward the field.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from ..designs.registry import DESIGNS, design_of
from ..workspace import DesignWorkspace, StudyResult, revolute_bound, robot_at_length

__all__ = [
    "convergence_figure",
    "draw_comparison",
    "draw_shape",
    "draw_workspace",
    "shapes_figure",
    "workspace_figure",
]


def _color(design: str) -> str:
    """The registered design's colour (grey for an unknown name)."""
    return DESIGNS[design].color if design in DESIGNS else "#7f7f7f"


def draw_workspace(ax: Axes, ws: DesignWorkspace, *, color: str | None = None) -> None:
    """The region inside A → B → C, filled, and its boundary, in mm."""
    c = color or _color(ws.design)
    poly = 1e3 * ws.polygon
    ax.fill(poly[:, 0], poly[:, 1], color=c, alpha=0.15, lw=0)
    ax.plot(
        poly[:, 0],
        poly[:, 1],
        color=c,
        lw=1.4,
        label=f"{ws.label}: {1e6 * ws.area:.1f} mm²",
    )


def draw_shape(
    ax: Axes,
    xy: NDArray[np.float64],
    robot: Any,
    *,
    color: str | None = None,
    alpha: float = 1.0,
) -> None:
    """One planar shape (node or sphere centres (n, 2) in m) of a design, to scale, in mm."""
    c = color or _color(robot.design)
    pts = 1e3 * np.asarray(xy, dtype=float)
    design_of(robot).draw_shape(ax, pts, robot, color=c, alpha=alpha)


def _bound(ax: Axes, length: float) -> None:
    t = np.linspace(0.0, np.pi, 200)
    r = 1e3 * length
    ax.plot(
        r * np.cos(t),
        r * np.sin(t),
        "k--",
        lw=0.8,
        label=f"revolute joint: {1e6 * revolute_bound(length):.1f} mm²",
    )


def _sampled(ws: DesignWorkspace, angles: Sequence[float], lengths: int) -> list:
    """Shapes to show: full length at ``angles`` (B) and 180° at ``lengths`` lengths (C)."""
    full = ws.sweeps[-1]
    out = []
    for a in angles:
        k = int(np.argmin(np.abs(full.angles_deg - a)))
        out.append(full.shapes[k])
    picks = np.unique(np.linspace(0, len(ws.sweeps) - 1, lengths).round().astype(int))
    out.extend(ws.sweeps[i].shapes[-1] for i in picks[:-1])
    return out


def shapes_figure(
    result: StudyResult,
    angles: Sequence[float] = (0, 30, 60, 90, 120, 150, 180),
    lengths: int = 5,
) -> Figure:
    """Sampled shapes of each design: full length as the field turns (B), and shorter robots
    at 180° (C), over the design's workspace outline."""
    n = len(result.designs)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), constrained_layout=True, squeeze=False)
    robots = {key: robot for key, robot, _l, _r in result.study.designs}
    for ax, ws in zip(axes[0], result.designs, strict=True):
        draw_workspace(ax, ws)
        full_robot = _full_robot(robots[ws.key], ws)
        for xy in _sampled(ws, angles, lengths):
            draw_shape(ax, xy, full_robot, alpha=0.9)
        ax.set_title(f"{ws.label} ({ws.sweeps[-1].model})", fontsize=10)
        _axes_style(ax)
    fig.suptitle(
        f"Sampled shapes, {1e3 * result.study.settings.field_strength:.0f} mT: the field at "
        f"{', '.join(str(int(a)) for a in angles)}° (full length) and at 180° (shorter)",
        fontsize=10,
    )
    return fig


def _full_robot(template: Any, ws: DesignWorkspace) -> Any:
    return robot_at_length(template, ws.sweeps[-1].length) or template


def _axes_style(ax: Axes) -> None:
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.grid(alpha=0.3)
    ax.axhline(0.0, color="k", lw=0.5)


def draw_comparison(ax: Axes, result: StudyResult) -> None:
    """Each design's region A → B → C with sampled shapes (the field at 45, 90, 135 and 180°)
    against the revolute-joint bound, in mm."""
    robots = {key: robot for key, robot, _l, _r in result.study.designs}
    length = result.study.settings.full_length
    for ws in result.designs:
        draw_workspace(ax, ws)
    _bound(ax, length)
    for ws in result.designs:
        full_robot = _full_robot(robots[ws.key], ws)
        for xy in _sampled(ws, (45, 90, 135, 180), 3):
            draw_shape(ax, xy, full_robot, alpha=0.6)
    _axes_style(ax)
    ax.legend(fontsize=8, loc="upper right")
    s = result.study.settings
    ax.set_title(
        f"Workspace (A → B → C) in a {1e3 * s.field_strength:.0f} mT field turned 0 → 180°, "
        f"lengths {1e3 * s.lengths[0]:g} → {1e3 * length:g} mm",
        fontsize=10,
    )


def workspace_figure(result: StudyResult) -> Figure:
    """The paper's workspace comparison: each design's region A → B → C with sampled shapes,
    against the revolute-joint bound; below, a close-up of the turn at the base (the shapes at
    180°, which give boundary C) and a table of the numbers."""
    fig = plt.figure(figsize=(12, 7.6), constrained_layout=True)
    grid = fig.add_gridspec(2, 2, height_ratios=[2.2, 1.0], width_ratios=[1.0, 1.25])
    draw_comparison(fig.add_subplot(grid[0, :]), result)
    robots = {key: robot for key, robot, _l, _r in result.study.designs}
    length = result.study.settings.full_length
    zoom = fig.add_subplot(grid[1, 0])
    for ws in result.designs:
        draw_workspace(zoom, ws)
        draw_shape(zoom, ws.sweeps[-1].shapes[-1], _full_robot(robots[ws.key], ws), alpha=0.8)
    zoom.set_xlim(-3.0, 3.0)
    zoom.set_ylim(-1.0, 3.5)
    _axes_style(zoom)
    zoom.set_title("close-up at the base: full length at 180° (the start of C)", fontsize=9)
    table = fig.add_subplot(grid[1, 1])
    table.axis("off")
    bound = 1e6 * revolute_bound(length)
    rows = [
        [
            ws.label,
            f"{1e6 * ws.area:.1f}",
            f"{1e6 * ws.area / bound:.1%}",
            f"{1e9 * ws.volume:.0f}",
            f"{1e3 * ws.min_turning_radius:.2f}",
            f"{1e3 * ws.full_length_turning_radius:.2f}",
            f"{1e3 * ws.u_turn_radius:.2f}",
        ]
        for ws in result.designs
    ]
    cells = table.table(
        cellText=rows,
        colLabels=["design", "area mm²", f"of {bound:.1f}", "volume mm³", "r_min C mm",
                   "r_min B mm", "U-turn mm"],
        loc="center",
    )  # fmt: skip
    cells.auto_set_font_size(False)
    cells.set_fontsize(8)
    cells.scale(1.0, 1.4)
    table.set_title(
        "r_min: smallest joint arc radius along C (all lengths) / along B (full length); "
        "U-turn: half the tip's offset at 180°",
        fontsize=8,
    )
    return fig


def convergence_figure(
    series: Mapping[str, tuple[NDArray[np.float64], NDArray[np.float64]]],
    *,
    xlabel: str,
    ylabel: str,
    title: str,
    slopes: Sequence[int] = (2,),
) -> Figure:
    """Log-log errors against a resolution, one line per series, with reference slopes.

    Parameters
    ----------
    series : mapping of label to (x, error)
        Resolutions (e.g. segments) and errors (e.g. tip error in mm), same length.
    slopes : sequence of int
        Draw lines ∝ x^(−slope) through the first point of the first series.
    """
    fig, ax = plt.subplots(figsize=(5.5, 4.2), constrained_layout=True)
    for label, (x, err) in series.items():
        ax.loglog(x, err, "o-", label=label, ms=4)
    if series:
        x0, e0 = (np.asarray(v, dtype=float) for v in next(iter(series.values())))
        xs = np.array([x0.min(), x0.max()])
        for sl in slopes:
            ax.loglog(xs, e0[0] * (xs / x0[0]) ** (-sl), "k:", lw=0.8, label=f"∝ N^-{sl}")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig
