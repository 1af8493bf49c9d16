"""Charts of bench results: time against error (Pareto front marked), time against chain length.

They read :class:`magchain.bench.runner.BenchRow` lists only, never solve.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .runner import BenchRow

__all__ = [
    "ERROR_FLOOR",
    "pareto_front",
    "plot_time_vs_error",
    "plot_time_vs_length",
    "time_vs_error_figure",
    "time_vs_length_figure",
]

ERROR_FLOOR = 1e-9
"""Errors below this (m) are drawn at it, so that the reference itself shows on a log axis."""

_MARKERS = "osD^v<>pPX*h"


def pareto_front(rows: Sequence[BenchRow]) -> list[BenchRow]:
    """The rows no other row beats in both time and error (successful rows with an error),
    sorted by time."""
    pts = sorted(
        (r for r in rows if r.success and math.isfinite(r.error_m)),
        key=lambda r: (r.time_s, r.error_m),
    )
    front: list[BenchRow] = []
    best = math.inf
    for r in pts:
        if r.error_m < best:
            front.append(r)
            best = r.error_m
    return front


def _style(names: Sequence[str]) -> dict[str, tuple[str, str]]:
    cmap = plt.get_cmap("tab10")
    return {
        n: (matplotlib.colors.to_hex(cmap(i % 10)), _MARKERS[i % len(_MARKERS)])
        for i, n in enumerate(names)
    }


def plot_time_vs_error(
    ax: Axes,
    rows: Sequence[BenchRow],
    title: str = "",
    style: dict[str, tuple[str, str]] | None = None,
) -> None:
    """Cold-solve time against error of one scene's rows, per method, the Pareto front joined
    and labelled ``model/method``; ``style``: method -> (colour, marker)."""
    methods = sorted({r.method for r in rows})
    style = style or _style(methods)
    for m in methods:
        pts = [r for r in rows if r.method == m and r.success and math.isfinite(r.error_m)]
        if not pts:
            continue
        color, marker = style[m]
        ax.scatter(
            [max(r.error_m, ERROR_FLOOR) for r in pts],
            [r.time_s for r in pts],
            color=color,
            marker=marker,
            s=22,
            label=m,
            zorder=3,
        )
    front = pareto_front(rows)
    if front:
        ax.plot(
            [max(r.error_m, ERROR_FLOOR) for r in front],
            [r.time_s for r in front],
            color="k",
            lw=1.0,
            ls="--",
            zorder=2,
            label="Pareto front",
        )
        for r in front:
            ax.annotate(
                f"{r.model}/{r.method}",
                (max(r.error_m, ERROR_FLOOR), r.time_s),
                fontsize=6,
                xytext=(3, 3),
                textcoords="offset points",
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    errs = [max(r.error_m, ERROR_FLOOR) for r in rows if r.success and math.isfinite(r.error_m)]
    if errs and max(errs) < 10.0 * min(errs):  # keep at least a decade on the axis
        mid = math.sqrt(max(errs) * min(errs))
        ax.set_xlim(mid / 10.0, mid * 10.0)
    ax.set_xlabel("largest sphere position error (m)")
    ax.set_ylabel("cold solve time (s)")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", lw=0.3, alpha=0.5)


def time_vs_error_figure(rows: Sequence[BenchRow]) -> Figure:
    """One panel per scene that has a reference (:func:`plot_time_vs_error`)."""
    scenes = [
        s
        for s in dict.fromkeys(r.scene for r in rows)
        if any(math.isfinite(r.error_m) for r in rows if r.scene == s)
    ]
    cols = min(3, max(1, len(scenes)))
    nrows = max(1, math.ceil(len(scenes) / cols))
    fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.6 * nrows), squeeze=False)
    style = _style(list(dict.fromkeys(r.method for r in rows)))
    for ax, scene in zip(axes.flat, scenes, strict=False):
        plot_time_vs_error(ax, [r for r in rows if r.scene == scene], scene, style)
    for ax in list(axes.flat)[len(scenes) :]:
        ax.set_visible(False)
    handles: dict[str, object] = {}  # label -> its first handle
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(lab, h)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=5, fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return fig


def plot_time_vs_length(ax: Axes, rows: Sequence[BenchRow], models: Sequence[str]) -> None:
    """Cold-solve time against chain length (the ``chain-N`` scenes), one line per method and
    model (line style by model), log-log."""
    chains = [r for r in rows if r.scene.startswith("chain-") and r.success]
    methods = list(dict.fromkeys(r.method for r in rows))
    style = _style(methods)
    dashes = ["-", "--", ":", "-."]
    for j, model in enumerate(models):
        for m in methods:
            pts = sorted((r.size, r.time_s) for r in chains if r.method == m and r.model == model)
            if len(pts) < 2:
                continue
            color, marker = style[m]
            ax.plot(
                [p[0] for p in pts],
                [p[1] for p in pts],
                color=color,
                marker=marker,
                ls=dashes[j % len(dashes)],
                ms=4,
                label=f"{m} ({model})",
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("spheres")
    ax.set_ylabel("cold solve time (s)")
    ax.grid(True, which="both", lw=0.3, alpha=0.5)
    ax.legend(fontsize=6, ncol=2)


def time_vs_length_figure(rows: Sequence[BenchRow], models: Sequence[str] | None = None) -> Figure:
    """:func:`plot_time_vs_length` on one axes; ``models`` default: every rung run on at least
    two chain lengths (at most four, all pairs first)."""
    if models is None:
        sizes: dict[str, set[int]] = {}
        for r in rows:
            if r.scene.startswith("chain-"):
                sizes.setdefault(r.model, set()).add(r.size)
        ranked = sorted((m for m, s in sizes.items() if len(s) >= 2), key=lambda m: m != "full")
        models = ranked[:4]
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    plot_time_vs_length(ax, rows, models)
    names = ("solid", "dashed", "dotted", "dash-dot")
    styles = ", ".join(f"{m}: {ls}" for m, ls in zip(models, names, strict=False))
    ax.set_title(f"design-comparison chain, 40 mT at 90° ({styles})", fontsize=9)
    fig.tight_layout()
    return fig
