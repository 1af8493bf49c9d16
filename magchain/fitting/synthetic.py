"""Synthetic measured centrelines with the errors of a camera, for examples, studies and tests.

A tracked centreline (active contour, then a skeleton, as in the paper's Sec. IV.A) is a chain of
pixels along the robot; its error is a smooth wander of the curve, not independent jumps from
pixel to pixel. :func:`camera_centreline` samples the robot's true centreline (base sphere centre,
every sphere centre, the distal pole of the last sphere) at the pixel ``spacing`` and displaces it
by Gaussian noise of standard deviation ``sigma`` per coordinate, correlated along the arc with a
Gaussian kernel of length ``correlation``; with an image-plane ``normal`` the noise lies in that
plane and the points are projected onto it (the camera sees no depth).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["WEBCAM", "camera_centreline", "true_centreline"]

WEBCAM = {"sigma": 0.15e-3, "correlation": 1.0e-3, "spacing": 0.1e-3}
"""A webcam's tracking error, m: 0.15 mm per coordinate (about 2 px at 0.07 mm/px, a C920 at
1080p framing a 130 mm field), correlated over 1 mm along the curve, a point every 0.1 mm."""


def true_centreline(positions: ArrayLike, tip: ArrayLike) -> NDArray[np.float64]:
    """The robot's centreline polyline: sphere centres (base first) then the tip, m."""
    return np.vstack([np.asarray(positions, dtype=float), np.asarray(tip, dtype=float)[None]])


def camera_centreline(
    positions: ArrayLike,
    tip: ArrayLike,
    rng: np.random.Generator,
    sigma: float = WEBCAM["sigma"],
    correlation: float = WEBCAM["correlation"],
    spacing: float = WEBCAM["spacing"],
    normal: ArrayLike | None = (0.0, 1.0, 0.0),
) -> NDArray[np.float64]:
    """Measured points along the centreline of one shape (module doc).

    Parameters
    ----------
    positions : array, shape (n, 3)
        Sphere centres, base first, m.
    tip : array, shape (3,)
        Distal pole of the last sphere, m.
    rng : numpy Generator
    sigma, correlation, spacing : float
        Noise per coordinate, its correlation length along the arc, point spacing; m.
        ``sigma`` 0: the exact centreline, sampled.
    normal : array (3,) or None
        Image-plane normal (None: noise in all three coordinates, no projection).

    Returns
    -------
    ndarray, shape (k, 3)
        The points in order from the base, m.
    """
    line = true_centreline(positions, tip)
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s_nodes = np.concatenate([[0.0], np.cumsum(seg)])
    k = max(int(np.ceil(s_nodes[-1] / spacing)) + 1, 2)
    s = np.linspace(0.0, s_nodes[-1], k)
    pts = np.column_stack([np.interp(s, s_nodes, line[:, i]) for i in range(3)])
    if sigma > 0.0:
        w = np.exp(-0.5 * ((s[:, None] - s[None, :]) / correlation) ** 2)
        w /= np.sqrt(np.sum(w**2, axis=1))[:, None]  # unit variance per point
        noise = sigma * (w @ rng.standard_normal((k, 3)))
        pts = pts + noise
    if normal is not None:
        n = np.asarray(normal, dtype=float)
        n = n / np.linalg.norm(n)
        origin = line[0]
        pts = pts - np.outer((pts - origin) @ n, n)
    return pts
