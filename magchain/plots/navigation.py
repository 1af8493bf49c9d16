"""Figures of an insertion: the sequence of shapes over the lumen, the insertion force, a GIF.

Drawn in the plane of the lumen's network as seen along its plate normal (x-y for the default
normal +z), in mm, to scale. Every function takes a finished insertion and draws; none solves.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon
from numpy.typing import NDArray

from ..designs.registry import design_of

__all__ = [
    "animate_insertion",
    "draw_insertion",
    "draw_insertion_force",
    "draw_lumen",
    "navigation_figure",
    "snapshot_steps",
]

LUMEN = "#e6e1d3"
TUBE = "#b07a3a"


def _plane(lumen: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two in-plane unit vectors (e1 along the entrance, e2 = n × e1) of the network's plane."""
    n = np.asarray(getattr(lumen, "normal", (0.0, 0.0, 1.0)), dtype=float)
    e1 = np.asarray(lumen.entrance_direction, dtype=float)
    e1 = e1 - (e1 @ n) * n
    e1 /= np.linalg.norm(e1)
    if abs(n @ np.array([0.0, 0.0, 1.0])) > 1.0 - 1e-12:  # the plate is x-y: draw x-y itself
        return np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]) * np.sign(n[2])
    return e1, np.cross(n, e1)


def _project(pts: NDArray[np.float64], basis: tuple[NDArray, NDArray]) -> NDArray[np.float64]:
    return 1e3 * np.column_stack([pts @ basis[0], pts @ basis[1]])


def _half_width(lumen: Any, branch: Any) -> NDArray[np.float64]:
    """Half the free width at each point of a branch, m."""
    k = len(branch.points)
    if lumen.cross_section == "rectangle":
        return np.full(k, 0.5 * lumen.width)
    if getattr(branch, "radii", None) is not None:
        return np.asarray(branch.radii, dtype=float)
    return np.full(k, 0.5 * lumen.diameter)


def draw_lumen(ax: Axes, lumen: Any, guide: float = 0.0) -> None:
    """Fill the lumen's free region (each segment's band and a disc at each vertex), in mm;
    ``guide`` m of the straight guide behind the entrance is drawn hatched."""
    basis = _plane(lumen)
    for br in lumen.branches:
        pts = _project(np.asarray(br.points, dtype=float), basis)
        hw = 1e3 * _half_width(lumen, br)
        for a, b, ra, rb in zip(pts[:-1], pts[1:], hw[:-1], hw[1:], strict=True):
            t = (b - a) / np.linalg.norm(b - a)
            nrm = np.array([-t[1], t[0]])
            quad = [a + ra * nrm, b + rb * nrm, b - rb * nrm, a - ra * nrm]
            ax.add_patch(Polygon(quad, closed=True, facecolor=LUMEN, edgecolor="none", zorder=0))
        ax.plot(pts[:, 0], pts[:, 1], ls=":", lw=0.6, color="0.55", zorder=0.5)
        mid = pts[len(pts) // 2 - (1 if len(pts) == 2 else 0)]
        if len(pts) == 2:
            mid = 0.8 * pts[1] + 0.2 * pts[0]
        ax.annotate(br.name, mid, fontsize=7, color="0.4", ha="center", va="center")
    if guide > 0.0:
        e = np.asarray(lumen.entrance_point, dtype=float)
        u = np.asarray(lumen.entrance_direction, dtype=float)
        a, b = _project(np.vstack([e - guide * u, e]), basis)
        br = lumen.branch(lumen.entrance)
        hw = 1e3 * _half_width(lumen, br)[0]
        t = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([-t[1], t[0]])
        quad = [a + hw * nrm, b + hw * nrm, b - hw * nrm, a - hw * nrm]
        ax.add_patch(
            Polygon(quad, closed=True, facecolor="none", edgecolor="0.7", hatch="///", lw=0)
        )


def _draw_shape(ax: Axes, run: Any, step: Any, color: Any, alpha: float = 1.0) -> None:
    """One step's robot (as its design draws a shape) and tube, projected on the lumen's
    plane."""
    lumen = run.scene.scene.lumen
    basis = _plane(lumen)
    robot = run.scene.scene.robot
    pos = np.asarray(step.equilibrium.positions, dtype=float)
    rob = _project(pos[: run.n_robot], basis)
    if run.tube_rows.stop > run.tube_rows.start:
        tube = _project(pos[run.tube_rows], basis)
        lw = 1e3 * run.scene.tube.outer_diameter * _points_per_mm(ax)
        ax.plot(
            tube[:, 0],
            tube[:, 1],
            color=TUBE,
            lw=max(lw, 1.0),
            alpha=0.35 * alpha,
            solid_capstyle="butt",
            zorder=1,
        )
    design_of(robot).draw_shape(ax, rob, robot, color=color, alpha=alpha)
    tip = _project(np.asarray(step.equilibrium.tip, dtype=float)[None, :], basis)[0]
    ax.plot(*tip, "o", ms=2.0, color="k", alpha=alpha, zorder=4)


def _points_per_mm(ax: Axes) -> float:
    """Line width in points of 1 mm at the axes' current scale (after limits are set)."""
    fig = ax.figure
    bbox = ax.get_window_extent().transformed(fig.dpi_scale_trans.inverted())
    x0, x1 = ax.get_xlim()
    return 72.0 * bbox.width / max(abs(x1 - x0), 1e-9)


def snapshot_steps(run: Any, count: int = 6) -> list[int]:
    """Indices of ``count`` steps spread evenly over the insertion, the last included."""
    n = len(run.steps)
    if n <= count:
        return list(range(n))
    return sorted({round(float(v)) for v in np.linspace(0, n - 1, count)})


def _limits(ax: Axes, run: Any) -> None:
    """The lumen and the inserted part of the robot (the tube behind the entrance is left out)."""
    lumen = run.scene.scene.lumen
    basis = _plane(lumen)
    pts = [np.asarray(b.points, dtype=float) for b in lumen.branches]
    pts += [np.asarray(s.equilibrium.positions, dtype=float)[: run.n_robot] for s in run.steps]
    xy = _project(np.vstack(pts), basis)
    pad = 1e3 * float(np.max([_half_width(lumen, b).max() for b in lumen.branches])) + 1.0
    ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
    ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    ax.set_aspect("equal")


def draw_insertion(ax: Axes, run: Any, indices: Sequence[int] | None = None) -> None:
    """The insertion sequence over the lumen: the shapes of ``indices`` (default: six steps
    spread over the insertion), light to dark, with the field direction at each."""
    lumen = run.scene.scene.lumen
    draw_lumen(ax, lumen)
    _limits(ax, run)
    idx = snapshot_steps(run) if indices is None else list(indices)
    colors = plt.cm.viridis(np.linspace(0.15, 0.9, max(len(idx), 1)))
    basis = _plane(lumen)
    for c, k in zip(colors, idx, strict=True):
        step = run.steps[k]
        _draw_shape(ax, run, step, c)
        b = _field_dir(step)
        if b is not None:
            tip = _project(np.asarray(step.equilibrium.tip, float)[None, :], basis)[0]
            v = np.array([b @ basis[0], b @ basis[1]]) * 3.0
            ax.annotate(
                "",
                xy=tip + v,
                xytext=tip,
                arrowprops={"arrowstyle": "->", "color": c, "lw": 1.0},
                zorder=5,
            )
        ax.plot([], [], "o", color=c, label=f"{1e3 * step.inserted:.1f} mm")
    ax.legend(fontsize=6, loc="upper right", title="inserted", title_fontsize=6)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")


def _field_dir(step: Any) -> NDArray[np.float64] | None:
    """Unit direction of the field at the step's tip (uniform field plus magnet), or None."""
    from ..physics.dipole import dipole_field

    env = step.env
    b = np.array(env.field_vector, dtype=float)
    if env.magnet is not None:
        tip = np.asarray(step.equilibrium.tip, dtype=float)
        m = env.magnet
        b = b + np.asarray(dipole_field(tip - np.asarray(m.position), m.moment_vector)).reshape(3)
    nb = float(np.linalg.norm(b))
    return b / nb if nb > 0.0 else None


def draw_insertion_force(ax: Axes, run: Any) -> None:
    """Insertion force (N) and the tip's advance against the inserted length (mm)."""
    s = 1e3 * np.array([st.inserted for st in run.steps])
    f = np.array([st.insertion_force for st in run.steps])
    ax.plot(s, 1e3 * f, color="k", lw=1.0)
    ax.set_xlabel("inserted (mm)")
    ax.set_ylabel("insertion force (mN)")
    snaps = [k for k, st in enumerate(run.steps) if st.equilibrium.snap]
    if snaps:
        ax.plot(s[snaps], 1e3 * f[snaps], "x", color="crimson", ms=4, label="snap")
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def navigation_figure(run: Any, title: str | None = None) -> Figure:
    """The insertion sequence over the lumen (left) and the insertion force (right)."""
    fig, axes = plt.subplots(
        1, 2, figsize=(10, 4.2), constrained_layout=True, gridspec_kw={"width_ratios": [1.6, 1]}
    )
    draw_insertion(axes[0], run)
    draw_insertion_force(axes[1], run)
    nav = run.scene
    fig.suptitle(title or f"{nav.name}: {run.status} ({nav.scene.robot.design})")
    return fig


def animate_insertion(run: Any, path: str, fps: int = 10, dpi: int = 80) -> None:
    """Write the insertion as a GIF (one frame per step) to ``path`` with Pillow."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(6, 4.5))
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.1, top=0.92)
    lumen = run.scene.scene.lumen
    draw_lumen(ax, lumen)
    _limits(ax, run)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    basis = _plane(lumen)
    title = ax.set_title("", fontsize=9)
    arrow = {"artist": None}

    def frame(k: int) -> None:
        for artist in [*ax.patches[len(static_patches) :], *ax.lines[len(static_lines) :]]:
            artist.remove()
        if arrow["artist"] is not None:
            arrow["artist"].remove()
            arrow["artist"] = None
        step = run.steps[k]
        _draw_shape(ax, run, step, "#4a7bb7")
        b = _field_dir(step)
        if b is not None:
            v = np.array([b @ basis[0], b @ basis[1]])
            arrow["artist"] = ax.annotate(
                "B",
                xy=(0.1 + 0.07 * v[0], 0.88 + 0.07 * v[1]),
                xytext=(0.1, 0.88),
                xycoords="axes fraction",
                arrowprops={"arrowstyle": "->", "color": "navy"},
                fontsize=7,
                color="navy",
            )
        force = step.insertion_force
        title.set_text(
            f"inserted {1e3 * step.inserted:.1f} mm, insertion force {1e3 * force:.1f} mN"
        )

    static_patches = list(ax.patches)
    static_lines = list(ax.lines)
    anim = FuncAnimation(fig, frame, frames=len(run.steps), interval=1000 // fps)
    try:
        anim.save(path, writer=PillowWriter(fps=fps), dpi=dpi)
    finally:
        plt.close(fig)
