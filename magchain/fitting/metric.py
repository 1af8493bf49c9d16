"""The paper's validation metric: how far each sphere centre is from the measured centreline.

The measured centreline of a step is the polyline through its measured points, in order. The error
of a sphere is the distance from its centre to that polyline (the nearest point on any of its
segments); the base sphere, clamped where the robot is held, is left out. The paper reports the
mean (and spread) over all spheres of all configurations; :func:`summary` gives mean, standard
deviation (of the population) and maximum.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Closest", "ErrorSummary", "closest_points", "sphere_errors", "summary"]


@dataclass(frozen=True)
class Closest:
    """Nearest points on a polyline to each of k query points.

    Attributes
    ----------
    points : ndarray, shape (k, 3)
        The nearest point of the polyline, m.
    distance : ndarray, shape (k,)
        Distance from each query point to it, m.
    tangent : ndarray, shape (k, 3)
        Unit direction of the segment the nearest point lies inside, or zeros where it is a
        vertex of the polyline (an end or a corner).
    """

    points: NDArray[np.float64]
    distance: NDArray[np.float64]
    tangent: NDArray[np.float64]

    def projector(self) -> NDArray[np.float64]:
        """Derivative of (query − nearest point) by the query point, shape (k, 3, 3): I − t tᵀ
        inside a segment (the nearest point slides along it), I at a vertex."""
        eye = np.eye(3)[None, :, :]
        return eye - self.tangent[:, :, None] * self.tangent[:, None, :]


def closest_points(query: ArrayLike, polyline: ArrayLike) -> Closest:
    """Nearest points on ``polyline`` (shape (m, 3), m >= 2, m) to ``query`` (shape (k, 3), m)."""
    q = np.atleast_2d(np.asarray(query, dtype=float))
    line = np.asarray(polyline, dtype=float)
    a, b = line[:-1], line[1:]
    ab = b - a
    len2 = np.einsum("ij,ij->i", ab, ab)
    safe = np.where(len2 > 0.0, len2, 1.0)
    # t[k, j]: the parameter along segment j of the point nearest query k
    t = np.einsum("kji,ji->kj", q[:, None, :] - a[None, :, :], ab) / safe[None, :]
    t = np.where(len2[None, :] > 0.0, np.clip(t, 0.0, 1.0), 0.0)
    near = a[None, :, :] + t[:, :, None] * ab[None, :, :]
    d2 = np.sum((q[:, None, :] - near) ** 2, axis=2)
    j = np.argmin(d2, axis=1)
    rows = np.arange(q.shape[0])
    pts = near[rows, j]
    tj = t[rows, j]
    inside = (tj > 0.0) & (tj < 1.0)
    tangent = np.where(
        inside[:, None], ab[j] / np.sqrt(safe[j])[:, None], np.zeros((q.shape[0], 3))
    )
    return Closest(pts, np.sqrt(d2[rows, j]), tangent)


def sphere_errors(positions: ArrayLike, polyline: ArrayLike) -> NDArray[np.float64]:
    """Distance (m) from every sphere centre but the base (``positions`` shape (n, 3), base
    first) to the measured centreline ``polyline`` (shape (m, 3)); shape (n − 1,)."""
    return closest_points(np.asarray(positions, dtype=float)[1:], polyline).distance


@dataclass(frozen=True)
class ErrorSummary:
    """Mean, standard deviation and maximum of sphere errors, in m."""

    mean: float
    std: float
    max: float

    def json(self) -> dict[str, float]:
        """``{"mean", "std", "max"}`` in m."""
        return {"mean": self.mean, "std": self.std, "max": self.max}


def summary(errors: Sequence[ArrayLike]) -> ErrorSummary:
    """The summary over all spheres of all steps (``errors``: one array per step, m)."""
    e = np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in errors])
    return ErrorSummary(float(np.mean(e)), float(np.std(e)), float(np.max(e)))
