"""The fit figure: measured centrelines against the shapes before and after, and the error per
step. Draws a :class:`magchain.fitting.result.FitResult`; never solves."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["fit_figure"]

_AXES = "xyz"


def _view(result: Any) -> tuple[int, int]:
    """The two world axes with the largest spread of the measured points (a side view)."""
    pts = np.concatenate([s.measured for s in result.steps])
    spread = np.ptp(pts, axis=0)
    a, b = sorted(np.argsort(spread)[1:])
    return int(a), int(b)


def _shapes(result: Any, ax: Any) -> None:
    i, j = _view(result)
    for k, step in enumerate(result.steps):
        m = step.measured * 1e3
        ax.plot(
            m[:, i], m[:, j], color="0.55", lw=2.5, alpha=0.6, label="measured" if k == 0 else None
        )
        b = step.before.positions * 1e3
        ax.plot(
            b[:, i],
            b[:, j],
            "--",
            color="tab:red",
            lw=0.9,
            marker="o",
            ms=2.5,
            label="scene values" if k == 0 else None,
        )
        a = step.after.positions * 1e3
        ax.plot(
            a[:, i],
            a[:, j],
            "-",
            color="tab:blue",
            lw=1.0,
            marker="o",
            ms=3,
            label="estimate" if k == 0 else None,
        )
    ax.set_aspect("equal")
    ax.set_xlabel(f"{_AXES[i]} (mm)")
    ax.set_ylabel(f"{_AXES[j]} (mm)")
    ax.legend(loc="best", fontsize=8)


def fit_figure(result: Any, ax: Any = None) -> Any:
    """The figure of ``result``: shapes (left) and per-step error (right); with ``ax``, only the
    shapes, drawn into it. Returns the Figure."""
    import matplotlib.pyplot as plt

    if ax is not None:
        _shapes(result, ax)
        return ax.figure
    fig, (left, right) = plt.subplots(
        1, 2, figsize=(11, 4.5), gridspec_kw={"width_ratios": [1.3, 1.0]}
    )
    _shapes(result, left)
    left.set_title(f"{result.scene}: {result.status}")
    n = len(result.steps)
    x = np.arange(n)
    before = [1e3 * float(np.mean(s.errors_before)) for s in result.steps]
    after = [1e3 * float(np.mean(s.errors_after)) for s in result.steps]
    right.bar(x - 0.2, before, 0.4, color="tab:red", alpha=0.7, label="scene values, mean")
    right.bar(x + 0.2, after, 0.4, color="tab:blue", alpha=0.8, label="estimate, mean")
    right.plot(
        x + 0.2,
        [1e3 * float(np.max(s.errors_after)) for s in result.steps],
        "v",
        color="tab:blue",
        ms=5,
        label="estimate, max",
    )
    right.set_xticks(
        x,
        [s.label or str(k) for k, s in enumerate(result.steps)],
        rotation=45,
        ha="right",
        fontsize=7,
    )
    right.set_ylabel("distance to measured centreline (mm)")
    right.set_title(
        f"mean error {1e3 * result.before.mean:.3f} -> {1e3 * result.after.mean:.3f} mm"
    )
    right.legend(fontsize=8)
    fig.tight_layout()
    return fig
