"""Lumen geometry: a network of branches, each a centreline polyline with a cross-section, and the
convex pieces whose union is the free region of a node's centre. Pure numpy, no solver.

The lumen
---------
A branch is a polyline of points (m). Its cross-section is a ``"rectangle"`` (``width`` in the
plane of the network, perpendicular to the plate ``normal``, and ``height`` along it; every
segment must lie in that plane) or a ``"circle"`` (``diameter``, or a wall radius per point that
varies linearly along each segment). Every branch but the entrance starts on a point or a segment
of another branch (within :data:`JOIN_TOL`); the branches form a tree rooted at the entrance.
The lumen is the union of its segments' *mitred prisms*: the straight channel of a segment cut by
the bisecting planes at its two ends, so that two segments of a branch meet without a gap or an
overlap. A branch's last point is a closed end (a flat wall through it, perpendicular to the last
segment), unless another branch starts there (the two then meet with flat ends, not mitred: the
outer corner of that bend is not part of the lumen); the entrance's first point is open, and
behind it lies a straight *guide* of the entrance's cross-section (where a tube outside the lumen
runs).

Convex pieces
-------------
The free region of a node of radius r (its centre at least r from every wall) is that union with
every wall moved in by r: not convex. It is covered by convex pieces, each given by six scalar
inequalities ``rows(q) >= 0`` on the node centre (:func:`piece_rows`):

- a *segment* piece: one segment's prism between its end planes;
- a *joint* piece, at every interior point of a branch and at the entrance: the intersection of
  the two neighbouring segments' prisms (each continued past its end) between the outer end
  planes of the two. It holds the whole neighbourhood of the bend, the outer corner included,
  and lies inside the lumen: a point of both prisms is, on either side of the bisecting plane,
  inside that side's mitred prism;
- the *guide* piece behind the entrance.

Each piece is a fixed-length row of numbers (:data:`PIECE_PARAMS`, in units of a model length
and shrunk by the node's radius, :meth:`Lumen.piece_table`), so a solver can take a node's piece
as parameters and switch pieces without being rebuilt (:mod:`magchain.lumen.walls`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InputError
from ..validate import in_range, positive_in_range, string, unit_vector

__all__ = [
    "CROSS_SECTIONS",
    "FREE_PIECE",
    "JOIN_TOL",
    "PIECE_PARAMS",
    "ROWS_PER_NODE",
    "Branch",
    "Location",
    "Lumen",
    "Piece",
    "piece_distances",
    "piece_gradients",
    "piece_rows",
]

CROSS_SECTIONS = ("rectangle", "circle")
JOIN_TOL = 1e-6
"""Largest distance in m from a branch's first point to the branch it starts on."""
MIN_SEGMENT = 1e-9
"""Shortest segment in m; a shorter one is degenerate (bad input)."""
FREE_PIECE = -1
"""The piece index of a node that no wall holds (e.g. a tube node outside the lumen)."""
BIG = 1.0e3
"""Half-width, in model lengths, that stands for "no wall" in a piece's numbers."""
ROWS_PER_NODE = 6
"""Inequalities per node: two per prism (two prisms) and two end planes."""
_PRISM = 19
PIECE_PARAMS = 2 * _PRISM + 8
"""Numbers per piece (:func:`piece_rows` gives their layout)."""
PIECE_KINDS = ("segment", "joint", "guide")


def _dot(a: Sequence[Any], b: Sequence[Any]) -> Any:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def piece_rows(c: Sequence[Any], q: Sequence[Any]) -> list[Any]:
    """The six inequalities ``>= 0`` of a piece at a node centre, in model lengths.

    Works on numbers, numpy arrays (``c[i]`` of shape (P,) for P pieces at once) and CasADi
    expressions alike.

    Parameters
    ----------
    c : sequence of :data:`PIECE_PARAMS` values
        Two prisms at offsets 0 and 19, each ``t (3), cs, u (3), cu, v (3), cv, wc, ρ0, ρ1, hu,
        hv, k1, k2``: with the axial coordinate s = t·q − cs and the lateral ones a = u·q − cu,
        b = v·q − cv, its rows are ``k1·(wc·((ρ0 + ρ1·s)² − a² − b²) + (1 − wc)·(hu² − a²))``
        and ``k2·(hv² − b²)`` (a circle of radius ρ(s) when wc = 1, the slab |a| <= hu
        otherwise, and the slab |b| <= hv). Then two end planes at 38 and 42, each ``n (3), d``:
        the row ``n·q − d``.
    q : sequence of 3 values
        The node centre in model lengths.
    """
    rows: list[Any] = []
    for o in (0, _PRISM):
        t, u, v = c[o : o + 3], c[o + 4 : o + 7], c[o + 8 : o + 11]
        s = _dot(t, q) - c[o + 3]
        a = _dot(u, q) - c[o + 7]
        b = _dot(v, q) - c[o + 11]
        wc, rho = c[o + 12], c[o + 13] + c[o + 14] * s
        hu, hv = c[o + 15], c[o + 16]
        rows.append(c[o + 17] * (wc * (rho * rho - a * a - b * b) + (1 - wc) * (hu * hu - a * a)))
        rows.append(c[o + 18] * (hv * hv - b * b))
    for o in (2 * _PRISM, 2 * _PRISM + 4):
        rows.append(_dot(c[o : o + 3], q) - c[o + 3])
    return rows


def piece_distances(table: NDArray[np.float64], q: ArrayLike) -> NDArray[np.float64]:
    """Signed distances (model lengths, >= 0 inside) from node centres ``q`` (shape (3,) or
    (N, 3)) to the six boundaries of every piece of ``table`` (shape (P, :data:`PIECE_PARAMS`)),
    shape (6, P) or (N, 6, P): the rows of :func:`piece_rows` as distances (a slab: h − |a|; a
    circle: (ρ(s) − |lat|)·cos α for a wall of slope tan α = ρ1)."""
    c = np.asarray(table, dtype=float)
    x = np.asarray(q, dtype=float)
    out = []
    for o in (0, _PRISM):
        s = x @ c[:, o : o + 3].T - c[:, o + 3]
        a = x @ c[:, o + 4 : o + 7].T - c[:, o + 7]
        b = x @ c[:, o + 8 : o + 11].T - c[:, o + 11]
        wc, rho1 = c[:, o + 12], c[:, o + 14]
        rho = c[:, o + 13] + rho1 * s
        circ = (rho - np.sqrt(a * a + b * b)) / np.sqrt(1.0 + rho1 * rho1)
        slab = c[:, o + 15] - np.abs(a)
        out.append(np.where(wc > 0.5, circ, slab))
        out.append(c[:, o + 16] - np.abs(b))
    for o in (2 * _PRISM, 2 * _PRISM + 4):
        out.append(x @ c[:, o : o + 3].T - c[:, o + 3])
    return np.stack(out, axis=-2)


def piece_gradients(c: NDArray[np.float64], q: ArrayLike) -> NDArray[np.float64]:
    """∂rows/∂q of :func:`piece_rows` for one piece's numbers ``c`` at ``q`` (model lengths),
    shape (6, 3)."""
    c = np.asarray(c, dtype=float)
    x = np.asarray(q, dtype=float)
    out = []
    for o in (0, _PRISM):
        t, u, v = c[o : o + 3], c[o + 4 : o + 7], c[o + 8 : o + 11]
        s = t @ x - c[o + 3]
        a = u @ x - c[o + 7]
        b = v @ x - c[o + 11]
        wc, rho1 = c[o + 12], c[o + 14]
        rho = c[o + 13] + rho1 * s
        circ = 2.0 * rho * rho1 * t - 2.0 * a * u - 2.0 * b * v
        out.append(c[o + 17] * (wc * circ + (1.0 - wc) * (-2.0 * a * u)))
        out.append(c[o + 18] * (-2.0 * b * v))
    for o in (2 * _PRISM, 2 * _PRISM + 4):
        out.append(c[o : o + 3].copy())
    return np.asarray(out)


def _free_prism() -> NDArray[np.float64]:
    out = np.zeros(_PRISM)
    out[15] = out[16] = BIG
    out[17] = out[18] = 0.5 / BIG
    return out


def _free_plane() -> NDArray[np.float64]:
    return np.array([0.0, 0.0, 0.0, -BIG])


def free_piece_params() -> NDArray[np.float64]:
    """The numbers of a piece that holds nothing (every row a large positive constant)."""
    return np.concatenate([_free_prism(), _free_prism(), _free_plane(), _free_plane()])


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / np.linalg.norm(v)


def _perpendicular(t: NDArray[np.float64]) -> NDArray[np.float64]:
    e = np.eye(3)[int(np.argmin(np.abs(t)))]
    return _unit(np.cross(t, e))


@dataclass(frozen=True, eq=False)
class Branch:
    """One branch of a lumen: a centreline polyline.

    Attributes
    ----------
    name : str
    points : ndarray, shape (k, 3)
        Centreline points in m, k >= 2, consecutive points at least :data:`MIN_SEGMENT` apart.
    radii : ndarray, shape (k,), or None
        Circle lumens: the wall radius at every point in m (linear along each segment); None:
        the lumen's ``diameter``.
    parent : str or None
        The branch this one starts on (set by :class:`Lumen`); None for the entrance.
    """

    name: str
    points: NDArray[np.float64]
    radii: NDArray[np.float64] | None = None
    parent: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", string("name", self.name))
        if not self.name:
            raise InputError("name", "must not be empty")
        pts = self.points
        if isinstance(pts, str | bytes) or not isinstance(pts, Sequence | np.ndarray):
            raise InputError("points", f"must be a list of [x, y, z] points; instead {pts!r}")
        rows = list(pts)
        if len(rows) < 2:
            raise InputError("points", f"must hold at least 2 points; instead received {len(rows)}")
        arr = np.empty((len(rows), 3))
        for i, row in enumerate(rows):
            if isinstance(row, str | bytes) or not isinstance(row, Sequence | np.ndarray):
                raise InputError(f"points[{i}]", f"must be [x, y, z]; instead received {row!r}")
            vals = list(row)
            if len(vals) != 3:
                raise InputError(f"points[{i}]", f"must have 3 components; instead {len(vals)}")
            arr[i] = [in_range(f"points[{i}][{j}]", v, "coordinate") for j, v in enumerate(vals)]
        lengths = np.linalg.norm(np.diff(arr, axis=0), axis=1)
        for j, ln in enumerate(lengths):
            if ln < MIN_SEGMENT:
                raise InputError(
                    f"points[{j + 1}]",
                    f"segment {j} is degenerate: it is {ln:.3g} m long (the same point twice)",
                )
        arr.setflags(write=False)
        object.__setattr__(self, "points", arr)
        if self.radii is not None:
            rad = self.radii
            if isinstance(rad, str | bytes) or not isinstance(rad, Sequence | np.ndarray):
                raise InputError("radii", f"must be a list of numbers; instead received {rad!r}")
            vals = list(rad)
            if len(vals) != len(arr):
                raise InputError(
                    "radii", f"must give one radius per point ({len(arr)}); instead {len(vals)}"
                )
            r = np.array([positive_in_range(f"radii[{i}]", v) for i, v in enumerate(vals)])
            r.setflags(write=False)
            object.__setattr__(self, "radii", r)

    @cached_property
    def lengths(self) -> NDArray[np.float64]:
        """Segment lengths in m, shape (k − 1,)."""
        return np.linalg.norm(np.diff(self.points, axis=0), axis=1)

    @cached_property
    def tangents(self) -> NDArray[np.float64]:
        """Unit segment directions, shape (k − 1, 3)."""
        return np.diff(self.points, axis=0) / self.lengths[:, None]

    @cached_property
    def arc(self) -> NDArray[np.float64]:
        """Arc length in m from the first point to every point, shape (k,)."""
        return np.concatenate([[0.0], np.cumsum(self.lengths)])

    @property
    def length(self) -> float:
        """Total centreline length in m."""
        return float(self.arc[-1])

    def point_at(self, s: float) -> NDArray[np.float64]:
        """The centreline point at arc length ``s`` m (clipped to the branch), shape (3,)."""
        s = float(np.clip(s, 0.0, self.length))
        k = int(np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self.lengths) - 1))
        return self.points[k] + (s - self.arc[k]) * self.tangents[k]

    def direction_at(self, s: float) -> NDArray[np.float64]:
        """The unit centreline direction at arc length ``s`` m, shape (3,)."""
        s = float(np.clip(s, 0.0, self.length))
        k = int(np.clip(np.searchsorted(self.arc, s, side="right") - 1, 0, len(self.lengths) - 1))
        return self.tangents[k].copy()

    def foot(self, point: ArrayLike) -> tuple[int, float, float]:
        """(segment, arc length s in m, distance in m) of the centreline point nearest ``point``."""
        q = np.asarray(point, dtype=float)
        rel = q - self.points[:-1]
        tt = np.clip(np.einsum("ij,ij->i", rel, self.tangents), 0.0, self.lengths)
        feet = self.points[:-1] + tt[:, None] * self.tangents
        dist = np.linalg.norm(q - feet, axis=1)
        k = int(np.argmin(dist))
        return k, float(self.arc[k] + tt[k]), float(dist[k])


@dataclass(frozen=True)
class Piece:
    """One convex piece of the free region (module doc).

    Attributes
    ----------
    index : int
        Its position in :attr:`Lumen.pieces`.
    kind : str
        ``"segment"``, ``"joint"`` or ``"guide"``.
    branch : str
        The branch it belongs to (a joint: the branch of its later segment).
    segments : tuple of (str, int)
        The segments whose prisms bound it (one; two for a joint; the guide: the entrance's
        first segment).
    """

    index: int
    kind: str
    branch: str
    segments: tuple[tuple[str, int], ...]


@dataclass(frozen=True)
class Location:
    """Where a point is in a lumen.

    Attributes
    ----------
    branch : str
        The branch of the piece that holds the point most deeply.
    segment : int
        The segment of that branch (0-based) nearest the point.
    s : float
        Arc length in m along the branch from its first point to the point's foot on the
        centreline (negative behind the entrance, in the guide).
    offset : ndarray, shape (3,)
        The point minus its foot, m.
    clearance : float
        Distance in m to the wall (negative: outside), :meth:`Lumen.clearance`.
    piece : int
        Index of that piece in :attr:`Lumen.pieces`.
    """

    branch: str
    segment: int
    s: float
    offset: NDArray[np.float64]
    clearance: float
    piece: int


@dataclass
class _Segment:
    branch: str
    k: int
    a: NDArray[np.float64]
    t: NDArray[np.float64]
    length: float
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    r0: float  # circle: wall radius at the start; rectangle: half width
    r1: float  # circle: wall radius at the end; rectangle: half width
    half_height: float  # rectangle: half height


@dataclass(frozen=True, eq=False)
class Lumen:
    """A validated network of branches with one cross-section (module doc). Lengths in m.

    Attributes
    ----------
    branches : tuple of Branch
        The first branch that does not start on another is the entrance unless ``entrance``
        names one.
    cross_section : str
        ``"rectangle"`` or ``"circle"``.
    width, height : float or None
        Rectangle: in the plane perpendicular to ``normal``, and along it.
    normal : tuple of 3 floats
        Rectangle: the plate normal (unit; default +z).
    diameter : float or None
        Circle: the wall diameter where a branch gives no ``radii``.
    entrance : str or None
        The branch the robot enters at its first point; None: the first branch.
    """

    branches: tuple[Branch, ...]
    cross_section: str = "rectangle"
    width: float | None = None
    height: float | None = None
    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    diameter: float | None = None
    entrance: str | None = None
    _segs: dict[str, list[_Segment]] = field(default_factory=dict, repr=False, compare=False)
    _tables: dict[tuple[float, float], NDArray[np.float64]] = field(
        default_factory=dict, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        cs = string("cross_section", self.cross_section)
        if cs not in CROSS_SECTIONS:
            raise InputError(
                "cross_section", f"must be one of {', '.join(CROSS_SECTIONS)}; instead {cs!r}"
            )
        branches = tuple(self.branches)
        if not branches:
            raise InputError("branches", "must hold at least one branch")
        for i, b in enumerate(branches):
            if not isinstance(b, Branch):
                raise InputError(f"branches[{i}]", f"must be a Branch; instead {b!r}")
        names = [b.name for b in branches]
        for i, n in enumerate(names):
            if n in names[:i]:
                raise InputError(f"branches[{i}].name", f"{n!r} names two branches")
        object.__setattr__(self, "normal", unit_vector("normal", self.normal))
        if cs == "rectangle":
            if self.width is None:
                raise InputError("width", "missing (a rectangle cross-section needs it)")
            if self.height is None:
                raise InputError("height", "missing (a rectangle cross-section needs it)")
            object.__setattr__(self, "width", positive_in_range("width", self.width))
            object.__setattr__(self, "height", positive_in_range("height", self.height))
            if self.diameter is not None:
                raise InputError("diameter", "is for circle cross-sections")
            for i, b in enumerate(branches):
                if b.radii is not None:
                    raise InputError(f"branches[{i}].radii", "are for circle cross-sections")
        else:
            for key in ("width", "height"):
                if getattr(self, key) is not None:
                    raise InputError(key, "is for rectangle cross-sections")
            if self.diameter is not None:
                object.__setattr__(self, "diameter", positive_in_range("diameter", self.diameter))
            for i, b in enumerate(branches):
                if b.radii is None and self.diameter is None:
                    raise InputError(
                        f"branches[{i}].radii", "missing (give radii or the lumen's diameter)"
                    )
        if self.entrance is None:
            object.__setattr__(self, "entrance", names[0])
        ent = string("entrance", self.entrance)
        if ent not in names:
            raise InputError("entrance", f"no branch is named {ent!r} (known: {', '.join(names)})")
        object.__setattr__(self, "branches", self._joined(branches, ent))
        self._build_segments()

    # -- validation ---------------------------------------------------------------------------
    def _joined(self, branches: tuple[Branch, ...], entrance: str) -> tuple[Branch, ...]:
        """The branches with their parents set; every branch but the entrance starts on another
        one, and following parents always reaches the entrance."""
        out: list[Branch] = []
        for i, b in enumerate(branches):
            if b.name == entrance:
                out.append(Branch(b.name, b.points, b.radii, None))
                continue
            best, where = None, np.inf
            for other in branches:
                if other.name == b.name:
                    continue
                _, _, dist = other.foot(b.points[0])
                if dist < where:
                    best, where = other.name, dist
            if best is None or where > JOIN_TOL:
                raise InputError(
                    f"branches[{i}].points[0]",
                    f"branch {b.name!r} starts on no other branch (its first point is "
                    f"{where:.3g} m from the nearest; it must lie on a point or a segment of "
                    "another branch)",
                )
            out.append(Branch(b.name, b.points, b.radii, best))
        parents = {b.name: b.parent for b in out}
        for i, b in enumerate(out):
            seen, cur = {b.name}, parents[b.name]
            while cur is not None:
                if cur in seen:
                    raise InputError(
                        f"branches[{i}].points[0]",
                        f"branch {b.name!r} does not lead back to the entrance {entrance!r}: "
                        "the branches start on each other in a loop",
                    )
                seen.add(cur)
                cur = parents[cur]
        return tuple(out)

    def _index(self, name: str) -> int:
        return [b.name for b in self.branches].index(name)

    def _build_segments(self) -> None:
        n = np.asarray(self.normal)
        for b in self.branches:
            i = self._index(b.name)
            segs = []
            for k in range(len(b.lengths)):
                t = b.tangents[k]
                if self.cross_section == "rectangle":
                    if abs(float(t @ n)) > 1e-6:
                        raise InputError(
                            f"branches[{i}].points[{k + 1}]",
                            "a rectangle channel lies in the plane perpendicular to "
                            f"lumen.normal; segment {k} leaves it",
                        )
                    u = _unit(np.cross(n, t))
                    v = n.copy()
                    r0 = r1 = 0.5 * float(self.width)
                    hh = 0.5 * float(self.height)
                else:
                    u = _perpendicular(t)
                    v = np.cross(t, u)
                    rad = b.radii
                    r0 = 0.5 * float(self.diameter) if rad is None else float(rad[k])
                    r1 = 0.5 * float(self.diameter) if rad is None else float(rad[k + 1])
                    hh = 0.0
                segs.append(
                    _Segment(b.name, k, b.points[k], t, float(b.lengths[k]), u, v, r0, r1, hh)
                )
            for k in range(1, len(segs)):
                c = float(segs[k - 1].t @ segs[k].t)
                if c < -1.0 + 1e-6:
                    raise InputError(
                        f"branches[{i}].points[{k}]", "the centreline turns back on itself here"
                    )
            for k, sg in enumerate(segs):  # both end planes must not cross inside the channel
                reach = 0.0
                for j in (k - 1, k + 1):
                    if 0 <= j < len(segs):
                        c = float(np.clip(segs[j].t @ sg.t, -1.0, 1.0))
                        reach += max(sg.r0, sg.r1) * np.tan(0.5 * np.arccos(c))
                if reach >= sg.length:
                    raise InputError(
                        f"branches[{i}].points[{k + 1}]",
                        f"segment {k} is too short for the bends at its ends ({sg.length:.3g} m; "
                        f"the bisecting planes cross inside the channel, {reach:.3g} m needed)",
                    )
            self._segs[b.name] = segs

    # -- queries ------------------------------------------------------------------------------
    def branch(self, name: str) -> Branch:
        """The branch named ``name``; InputError naming ``name`` when there is none."""
        for b in self.branches:
            if b.name == name:
                return b
        raise InputError("branch", f"no branch is named {name!r} (known: {', '.join(self.names)})")

    @property
    def names(self) -> tuple[str, ...]:
        """Branch names, in order."""
        return tuple(b.name for b in self.branches)

    @property
    def entrance_point(self) -> NDArray[np.float64]:
        """First point of the entrance branch, m, shape (3,)."""
        return self.branch(str(self.entrance)).points[0].copy()

    @property
    def entrance_direction(self) -> NDArray[np.float64]:
        """Unit direction of the entrance branch's first segment, shape (3,)."""
        return self.branch(str(self.entrance)).tangents[0].copy()

    def half_sizes(self) -> NDArray[np.float64]:
        """The smallest free half-extent of every segment in m (rectangle: min of half width and
        half height; circle: the smaller end radius), one per segment of every branch."""
        out = []
        for b in self.branches:
            for sg in self._segs[b.name]:
                h = min(sg.r0, sg.r1)
                out.append(min(h, sg.half_height) if self.cross_section == "rectangle" else h)
        return np.asarray(out)

    def opening(self) -> float:
        """The narrowest free width in m over the network (twice :meth:`half_sizes`' least)."""
        return 2.0 * float(np.min(self.half_sizes()))

    def check_robot(self, radius: float, key: str = "lumen") -> None:
        """InputError naming the key that makes it too narrow when a node of ``radius`` m does
        not fit (it needs a free half-extent > radius everywhere)."""
        for b in self.branches:
            i = self._index(b.name)
            for sg in self._segs[b.name]:
                if self.cross_section == "rectangle":
                    if sg.r0 <= radius:
                        raise InputError(
                            f"{key}.width",
                            f"the lumen ({self.width!r} m wide) is narrower than the robot "
                            f"({2 * radius!r} m)",
                        )
                    if sg.half_height <= radius:
                        raise InputError(
                            f"{key}.height",
                            f"the lumen ({self.height!r} m high) is narrower than the robot "
                            f"({2 * radius!r} m)",
                        )
                elif min(sg.r0, sg.r1) <= radius:
                    where = (
                        f"{key}.diameter"
                        if b.radii is None
                        else f"{key}.branches[{i}].radii[{sg.k if sg.r0 <= sg.r1 else sg.k + 1}]"
                    )
                    raise InputError(
                        where,
                        f"the lumen ({2 * min(sg.r0, sg.r1)!r} m across in branch {b.name!r}) is "
                        f"narrower than the robot ({2 * radius!r} m)",
                    )

    # -- pieces -------------------------------------------------------------------------------
    def _closed_end(self, b: Branch) -> bool:
        last = b.points[-1]
        return not any(
            o.parent == b.name and np.linalg.norm(o.points[0] - last) <= JOIN_TOL
            for o in self.branches
        )

    @cached_property
    def _layout(self) -> tuple[tuple[Piece, ...], list[tuple[Any, ...]]]:
        """Pieces and, per piece, (prism A, prism B, start plane, end plane) in SI, where a
        prism is a _Segment (or ("guide", seg)) and a plane is (n, point, wall) or None."""
        pieces: list[Piece] = []
        specs: list[tuple[Any, ...]] = []
        ent = str(self.entrance)

        def start_plane(b: Branch, k: int) -> tuple[Any, ...]:
            segs = self._segs[b.name]
            if k > 0:
                nrm = _unit(segs[k - 1].t + segs[k].t)
                return (nrm, b.points[k], False)
            return (segs[0].t.copy(), b.points[0], False)  # entrance: the guide behind it

        def end_plane(b: Branch, k: int) -> tuple[Any, ...]:
            segs = self._segs[b.name]
            if k < len(segs) - 1:
                return (-_unit(segs[k].t + segs[k + 1].t), b.points[k + 1], False)
            return (-segs[k].t, b.points[k + 1], self._closed_end(b))

        for b in self.branches:
            segs = self._segs[b.name]
            for k, sg in enumerate(segs):
                pieces.append(Piece(len(pieces), "segment", b.name, ((b.name, k),)))
                specs.append((sg, None, start_plane(b, k), end_plane(b, k)))
            for k in range(1, len(segs)):
                pieces.append(Piece(len(pieces), "joint", b.name, ((b.name, k - 1), (b.name, k))))
                specs.append((segs[k - 1], segs[k], start_plane(b, k - 1), end_plane(b, k)))
        s0 = self._segs[ent][0]
        guide_end = (-s0.t, s0.a, False)
        pieces.append(Piece(len(pieces), "guide", ent, ((ent, 0),)))
        specs.append((("guide", s0), None, None, guide_end))
        pieces.append(Piece(len(pieces), "joint", ent, ((ent, 0),)))
        specs.append((("guide", s0), s0, None, end_plane(self.branch(ent), 0)))
        return tuple(pieces), specs

    @property
    def pieces(self) -> tuple[Piece, ...]:
        """The convex pieces of the free region (module doc)."""
        return self._layout[0]

    def _prism_params(self, spec: Any, radius: float, scale: float) -> NDArray[np.float64]:
        out = np.zeros(_PRISM)
        if spec is None:
            return _free_prism()
        guide = isinstance(spec, tuple)
        sg: _Segment = spec[1] if guide else spec
        a = sg.a / scale
        out[0:3], out[3] = sg.t, sg.t @ a
        out[4:7], out[7] = sg.u, sg.u @ a
        out[8:11], out[11] = sg.v, sg.v @ a
        if self.cross_section == "rectangle":
            hu, hv = (sg.r0 - radius) / scale, (sg.half_height - radius) / scale
            out[15], out[16] = hu, hv
            out[17], out[18] = 0.5 / hu, 0.5 / hv
        else:
            slope = 0.0 if guide else (sg.r1 - sg.r0) / sg.length
            cos_a = 1.0 / np.sqrt(1.0 + slope * slope)
            rho0 = (sg.r0 - radius / cos_a) / scale
            rho1 = slope
            rho_end = rho0 + rho1 * sg.length / scale
            out[12], out[13], out[14] = 1.0, rho0, rho1
            out[15] = out[16] = BIG
            out[17] = 0.5 * cos_a / max(rho0, rho_end)
            out[18] = 0.5 / BIG
        return out

    @staticmethod
    def _plane_params(spec: Any, radius: float, scale: float) -> NDArray[np.float64]:
        if spec is None:
            return _free_plane()
        nrm, point, wall = spec
        d = (float(nrm @ point) + (radius if wall else 0.0)) / scale
        return np.array([nrm[0], nrm[1], nrm[2], d])

    def piece_table(self, radius: float, scale: float) -> NDArray[np.float64]:
        """Every piece's numbers for a node of ``radius`` m, lengths in units of ``scale`` m,
        shape (len(pieces), :data:`PIECE_PARAMS`)."""
        key = (float(radius), float(scale))
        cache = self._tables
        if key not in cache:
            rows = [
                np.concatenate(
                    [
                        self._prism_params(pa, radius, scale),
                        self._prism_params(pb, radius, scale),
                        self._plane_params(p0, radius, scale),
                        self._plane_params(p1, radius, scale),
                    ]
                )
                for pa, pb, p0, p1 in self._layout[1]
            ]
            table = np.asarray(rows)
            table.setflags(write=False)
            cache[key] = table
        return cache[key]

    def depths(self, point: ArrayLike, radius: float = 0.0) -> NDArray[np.float64]:
        """How deep ``point`` (m) lies inside every piece for a node of ``radius`` m: the least
        of the piece's rows, in m (>= 0 inside), shape (len(pieces),)."""
        q = np.asarray(point, dtype=float)
        return np.min(piece_distances(self.piece_table(radius, 1.0), q), axis=0)

    def clearance(self, points: ArrayLike, radius: float = 0.0) -> NDArray[np.float64]:
        """Distance in m from each point (shape (m, 3) or (3,)) to the wall, less ``radius``
        (negative: outside, or closer than ``radius``).

        The largest depth over the pieces: exact where the nearest wall bounds the piece that
        holds the point most deeply (everywhere but near junctions, bends and the entrance,
        where it may be less than the true distance, never more; on a tapering circle lumen
        the wall's slope is accounted for).
        """
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        table = self.piece_table(radius, 1.0)
        out = np.max(np.min(piece_distances(table, pts), axis=1), axis=1)
        return out if np.ndim(points) > 1 else out[:1].reshape(())

    def locate(self, point: ArrayLike) -> Location:
        """Where ``point`` (m) is (:class:`Location`)."""
        q = np.asarray(point, dtype=float)
        dep = self.depths(q)
        j = int(np.argmax(dep))
        piece = self.pieces[j]
        b = self.branch(piece.branch)
        if piece.kind == "guide":
            s = float((q - b.points[0]) @ b.tangents[0])
            foot = b.points[0] + s * b.tangents[0]
            return Location(b.name, 0, s, q - foot, float(dep[j]), j)
        k, s, _ = b.foot(q)
        if piece.kind == "joint" and len(piece.segments) == 1:  # the entrance joint
            s0 = float((q - b.points[0]) @ b.tangents[0])
            if s0 < 0.0:
                foot = b.points[0] + s0 * b.tangents[0]
                return Location(b.name, 0, s0, q - foot, float(dep[j]), j)
        return Location(b.name, k, s, q - b.point_at(s), float(dep[j]), j)

    def check_inside(self, point: ArrayLike, radius: float, key: str = "base.position") -> None:
        """InputError naming ``key`` unless a node of ``radius`` m centred at ``point`` lies
        inside the lumen (the union of the segment pieces: the guide behind the entrance does not
        count)."""
        q = np.asarray(point, dtype=float)
        dep = self.depths(q, radius)
        inside = [d for d, pc in zip(dep, self.pieces, strict=True) if pc.kind == "segment"]
        if not inside or max(inside) < -1e-12:
            raise InputError(
                key,
                f"{q.tolist()!r} lies outside the lumen (a node of radius {radius!r} m centred "
                f"there is {-max(inside) if inside else np.inf:.3g} m too far out)",
            )
