"""Steering policies: the field (or the magnet's pose) to apply at each step of an insertion.

The paper steers by hand (Sec. IV.B): the tube is pushed until the tip reaches a bifurcation,
then the magnet under the plate is turned so that its field points down the side channel, and
insertion continues. :class:`PathPolicy` is that procedure as a rule: the field points along
the branch the tip is in, and as the tip comes to the junction with the next branch on the way
to the target it turns, over a path length ``turn``, to that branch's direction. The direction
is read ``lead`` ahead of the tip along the path (default: at the tip).

For a uniform field (an electromagnetic navigation system) that direction, at the policy's
strength, is the field. For a permanent magnet (the paper's N52 cylinder under the plate)
:func:`magnet_pose_for_field` places the magnet on the chosen side of the tip and turns its
dipole so that its field at the tip is exactly the wanted vector: a point dipole's field is
linear in its moment, B = k(3n̂n̂ᵀ − I)m̂ with n̂ the unit vector from the magnet to the tip and
k = μ0|m|/(4πh³), so m̂ ∝ (3n̂n̂ᵀ − I)⁻¹b̂ = (3/2)(n̂·b̂)n̂ − b̂ and the distance h follows from
|B| in closed form.

Everything here is NumPy on plain arrays: the lumen is given as its branches' centrelines.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..physics.dipole import MU_0

__all__ = [
    "Path",
    "PathPolicy",
    "SteerCommand",
    "branch_path",
    "magnet_pose_for_field",
    "project_on_polyline",
]

JOIN_TOL = 1e-9
"""Distance in m within which a branch's first point counts as lying on another branch."""


def _arc(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """Cumulative arc length of a polyline's vertices (shape (k,)), m."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])


def project_on_polyline(
    point: NDArray[np.float64], pts: NDArray[np.float64]
) -> tuple[float, float, NDArray[np.float64]]:
    """The nearest point of a polyline to ``point``.

    Parameters
    ----------
    point : ndarray, shape (3,)
        m.
    pts : ndarray, shape (k, 3)
        The polyline's vertices, m (k >= 2).

    Returns
    -------
    arc : float
        Arc length from the first vertex to the nearest point, m.
    distance : float
        Distance from ``point`` to it, m.
    tangent : ndarray, shape (3,)
        Unit direction of the segment it lies on.
    """
    a, b = pts[:-1], pts[1:]
    seg = b - a
    lens = np.linalg.norm(seg, axis=1)
    t = np.clip(np.einsum("ij,ij->i", point - a, seg) / lens**2, 0.0, 1.0)
    near = a + t[:, None] * seg
    dist = np.linalg.norm(point - near, axis=1)
    k = int(np.argmin(dist))
    arc = float(np.sum(lens[:k]) + t[k] * lens[k])
    return arc, float(dist[k]), seg[k] / lens[k]


@dataclass(frozen=True)
class Path:
    """The centreline from the entrance to the target, through the branches in between.

    Attributes
    ----------
    branches : tuple of str
        Branch names in order, the entrance first, the target last.
    points : ndarray, shape (k, 3)
        The path's vertices, m.
    starts : ndarray, shape (len(branches),)
        Arc length along the path where each branch's part begins, m (0 for the entrance; the
        junction with the previous branch for the others).

    Every branch's part of the path begins at its own first point (the entrance's first point,
    or the junction a branch starts at), so a point's arc length along a branch plus the
    branch's ``starts`` entry is its arc length along the path.
    """

    branches: tuple[str, ...]
    points: NDArray[np.float64]
    starts: NDArray[np.float64]

    @property
    def arc(self) -> NDArray[np.float64]:
        """Arc length of each vertex, m."""
        return _arc(self.points)

    def tangent_at(self, s: float) -> NDArray[np.float64]:
        """Unit tangent of the path at arc length ``s`` (clamped to the path), shape (3,)."""
        arc = self.arc
        k = int(np.clip(np.searchsorted(arc, s, side="right") - 1, 0, len(arc) - 2))
        d = self.points[k + 1] - self.points[k]
        return d / np.linalg.norm(d)

    def segment_tangents(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Arc length of each interior vertex (shape (k − 2,)) and the unit tangents of the
        segments (shape (k − 1, 3))."""
        d = np.diff(self.points, axis=0)
        return self.arc[1:-1], d / np.linalg.norm(d, axis=1, keepdims=True)


def _slerp(a: NDArray[np.float64], b: NDArray[np.float64], w: float) -> NDArray[np.float64]:
    c = float(np.clip(a @ b, -1.0, 1.0))
    if c > 1.0 - 1e-12:
        return a
    if c < -1.0 + 1e-12:  # antiparallel: turn through the perpendicular nearest to the plane
        perp = np.cross(a, np.eye(3)[int(np.argmin(np.abs(a)))])
        w_vec = perp / np.linalg.norm(perp)
        ang = np.pi
    else:
        ang = float(np.arccos(c))
        w_vec = (b - c * a) / np.linalg.norm(b - c * a)
    return np.cos(w * ang) * a + np.sin(w * ang) * w_vec


def branch_path(branches: Mapping[str, NDArray[np.float64]], entrance: str, target: str) -> Path:
    """The path from ``entrance``'s first point to the end of ``target``.

    Branches join where one starts on another; the path follows branches from their first
    points, so ``target`` must be ``entrance`` or reached from it through branches that each
    start on the one before.

    Parameters
    ----------
    branches : mapping of str to ndarray, shape (k, 3)
        Centrelines, m.

    Raises
    ------
    InputError
        ``steer.target`` names no branch or one not reached from the entrance that way.
    """
    if target not in branches:
        raise InputError(
            "steer.target",
            f"no branch named {target!r} (branches: {', '.join(branches)})",
        )
    parent: dict[str, tuple[str, float]] = {}
    for name, pts in branches.items():
        first = np.asarray(pts[0], dtype=float)
        for other, opts in branches.items():
            if other == name:
                continue
            arc, dist, _ = project_on_polyline(first, np.asarray(opts, dtype=float))
            if dist <= JOIN_TOL:
                parent[name] = (other, arc)
                break
    chain = [target]
    while chain[-1] != entrance:
        if chain[-1] not in parent or len(chain) > len(branches):
            raise InputError(
                "steer.target",
                f"branch {target!r} cannot be reached from the entrance {entrance!r} by "
                "following branches from their first points",
            )
        chain.append(parent[chain[-1]][0])
    chain.reverse()
    pts: list[NDArray[np.float64]] = []
    starts = [0.0]
    total = 0.0
    for i, name in enumerate(chain):
        bp = np.asarray(branches[name], dtype=float)
        if i + 1 < len(chain):
            cut = parent[chain[i + 1]][1]
            seg_arc = _arc(bp)
            keep = [bp[k] for k in range(len(bp)) if seg_arc[k] < cut - JOIN_TOL]
            k = int(np.searchsorted(seg_arc, cut, side="right") - 1)
            k = min(k, len(bp) - 2)
            u = (bp[k + 1] - bp[k]) / np.linalg.norm(bp[k + 1] - bp[k])
            junction = bp[k] + (cut - seg_arc[k]) * u
            part = np.vstack([*keep, junction])
        else:
            part = bp
        if pts:
            part = part[1:]  # its first point is the junction, already on the path
        pts.extend(part)
        if i + 1 < len(chain):
            whole = np.asarray(pts)
            total = float(np.sum(np.linalg.norm(np.diff(whole, axis=0), axis=1)))
            starts.append(total)
    return Path(
        branches=tuple(chain),
        points=np.asarray(pts, dtype=float),
        starts=np.asarray(starts),
    )


@dataclass(frozen=True)
class SteerCommand:
    """What the policy applies at one step.

    Attributes
    ----------
    direction : ndarray, shape (3,)
        Unit direction of the field wanted at the tip.
    strength : float
        |B| wanted at the tip, T.
    path_arc : float
        The tip's arc length along the path, m (NaN when the tip is off the path).
    """

    direction: NDArray[np.float64]
    strength: float
    path_arc: float


class PathPolicy:
    """The paper's manual steering as a rule (module doc).

    Parameters
    ----------
    path : Path
    branches : mapping of str to ndarray, shape (k, 3)
        Every branch's centreline, m.
    strength : float
        |B| at the tip, T.
    lead, turn : float
        Read-out distance ahead of the tip and the path length over which the field turns at a
        junction, m.
    """

    def __init__(
        self,
        path: Path,
        branches: Mapping[str, NDArray[np.float64]],
        strength: float,
        lead: float = 0.0,
        turn: float = 2.5e-3,
    ) -> None:
        self.path = path
        self.branches = {k: np.asarray(v, dtype=float) for k, v in branches.items()}
        self.strength = float(strength)
        self.lead = float(lead)
        self.turn = float(turn)
        self._last = path.tangent_at(0.0)

    def tip_arc(self, tip: NDArray[np.float64], tip_branch: str | None) -> float:
        """The tip's arc length along the path, m: its projection on the branch it is in, when
        that branch is on the path (NaN otherwise)."""
        if tip_branch is None or tip_branch not in self.path.branches:
            return float("nan")
        i = self.path.branches.index(tip_branch)
        arc, _, _ = project_on_polyline(np.asarray(tip, float), self.branches[tip_branch])
        return float(self.path.starts[i] + arc)

    def direction_at(self, s: float) -> NDArray[np.float64]:
        """The field direction for a read-out point at path arc length ``s``: the path's
        tangent, turned smoothly over ``turn`` before each vertex to the next segment's."""
        knots, tangents = self.path.segment_tangents()
        k = int(np.clip(np.searchsorted(knots, s, side="right"), 0, len(tangents) - 1))
        u = tangents[k]
        if k < len(knots):  # the turn toward the next segment, completed at its vertex
            w = (s - (knots[k] - self.turn)) / self.turn
            if w > 0.0:
                u = _slerp(u, tangents[k + 1], min(w, 1.0))
        return u / np.linalg.norm(u)

    def command(self, tip: NDArray[np.float64], tip_branch: str | None) -> SteerCommand:
        """The field to apply, given the tip (m) and the branch it is in at the last shape."""
        s = self.tip_arc(tip, tip_branch)
        if np.isfinite(s):
            self._last = self.direction_at(s + self.lead)
        return SteerCommand(self._last.copy(), self.strength, s)


def magnet_pose_for_field(
    tip: Sequence[float] | NDArray[np.float64],
    field: Sequence[float] | NDArray[np.float64],
    moment: float,
    side: Sequence[float] | NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The pose of a point-dipole magnet on ``side`` of ``tip`` whose field there is ``field``.

    Parameters
    ----------
    tip : array-like, shape (3,)
        Where the field is wanted, m.
    field : array-like, shape (3,)
        The flux density wanted there, T (non-zero).
    moment : float
        The magnet's dipole moment |m|, A m².
    side : array-like, shape (3,)
        Unit vector from ``tip`` toward the magnet's centre.

    Returns
    -------
    position : ndarray, shape (3,)
        The magnet's centre, m: ``tip + h·side`` with h = (μ0|m|/(4π|B||v|))^(1/3).
    direction : ndarray, shape (3,)
        Its unit dipole direction v/|v|, v = (3/2)(n̂·b̂)n̂ − b̂, n̂ = −side.
    """
    b = np.asarray(field, dtype=float)
    strength = float(np.linalg.norm(b))
    if not strength > 0.0:
        raise InputError("steer.strength", "the wanted field must be non-zero")
    n = -np.asarray(side, dtype=float) / np.linalg.norm(side)
    bh = b / strength
    v = 1.5 * (n @ bh) * n - bh
    nv = float(np.linalg.norm(v))
    h = (MU_0 * moment / (4.0 * np.pi * strength * nv)) ** (1.0 / 3.0)
    return np.asarray(tip, dtype=float) - h * n, v / nv
