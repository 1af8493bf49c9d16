"""Drawing helpers the designs share (numpy only; the designs' drawers call matplotlib)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["SKIN", "SPHERE", "band", "outline"]

SKIN = "#9ec5e8"
SPHERE = "#7d7d7d"


def outline(pts: NDArray[np.float64], radius: float) -> tuple[NDArray, NDArray]:
    """The two offset curves of a planar polyline at ``radius`` (same units)."""
    tang = np.gradient(pts, axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-15)
    normal = np.stack([-tang[:, 1], tang[:, 0]], axis=1)
    return pts + radius * normal, pts - radius * normal


def band(pts: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """The closed outline (k, 2) of a planar polyline thickened to ``radius`` on either side."""
    a, b = outline(pts, radius)
    return np.vstack([a, b[::-1]])
