"""Wall contact for any symbolic robot model: every constrained node stays in its convex piece.

:func:`with_walls` takes any :class:`~magchain.models.base.SymbolicModel` (ball chain at any
rung but the planar ones, either rod, a model with a tube in front) and returns the same model
with :data:`~magchain.lumen.geometry.ROWS_PER_NODE` more inequalities per constrained node:
the rows of :func:`~magchain.lumen.geometry.piece_rows` of the piece the node is assigned to,
written in the node's position (the model's ``positions``, so no design-specific code). Which
piece a node is in is *parameters*: the piece's numbers, shrunk by the node's radius, are
appended to the parameter vector after the model's own, so moving a node to another piece needs
no rebuild. The walls are frictionless and unilateral: inequalities like the model's others,
active constraints in the stability test, their curvature in the Hessian of the Lagrangian.

The wall's force on a node is its rows' multipliers times their gradients, in N:
F = −(E0/L)·Σ λ_r ∇_q g_r (Lagrangian f + λᵀg, λ_r <= 0 on an active g_r >= 0; ∇ in model
lengths), so it points into the lumen and never pulls.

How nodes are given pieces (the free region is a union of convex pieces, not convex) is
:mod:`magchain.lumen.contact`'s rule.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..designs.registry import design_of
from ..errors import InputError
from ..models.base import SymbolicModel
from .geometry import (
    FREE_PIECE,
    PIECE_PARAMS,
    ROWS_PER_NODE,
    Lumen,
    free_piece_params,
    piece_distances,
    piece_gradients,
    piece_rows,
)

__all__ = ["Assignment", "Contact", "Walls", "node_radii", "with_walls"]

TOUCH_GAP = 1e-6
"""A wall row touches its node when the node is at most this far from it (model lengths)."""
TOUCH_MULTIPLIER = 1e-8
"""Least multiplier (E0 per model length) of a wall row that pushes its node."""

Assignment = tuple[int, ...]
"""The piece of every constrained node (an index into ``Lumen.pieces``, or FREE_PIECE)."""


def node_radii(robot: Any, model: SymbolicModel) -> NDArray[np.float64]:
    """The radius in m of every node of ``model``, a model of ``robot`` (one per row of its
    ``positions``): half the sphere diameter for a ball chain; half the rod diameter for a rod,
    and for a tip-magnet rod's two magnet nodes half the larger of rod and magnet diameter."""
    return design_of(robot).node_radii(robot, int(model.positions.shape[0]))


@dataclass(frozen=True)
class Contact:
    """A wall's force on one node.

    Attributes
    ----------
    node : int
        Row of the model's ``positions`` (the sphere index in the JSON).
    branch : str
        The branch of the node's piece.
    force : ndarray, shape (3,)
        The wall's force on the node, N (into the lumen).
    """

    node: int
    branch: str
    force: NDArray[np.float64]

    def json(self) -> dict[str, Any]:
        """``{"sphere": i, "branch": name, "force": [fx, fy, fz]}``."""
        return {"sphere": int(self.node), "branch": self.branch, "force": self.force.tolist()}


@dataclass(frozen=True, eq=False)
class Walls:
    """The walls added to a model by :func:`with_walls` (``model.meta["walls"]``).

    Attributes
    ----------
    lumen : Lumen
    nodes : tuple of int
        The constrained rows of the model's ``positions``.
    radii : ndarray, shape (len(nodes),)
        Their radii in m.
    length_scale, energy_scale : float
        The model's m and J per unit.
    p_start, g_start : int
        Index of the first wall parameter in p and of the first wall row in g.
    sampled : bool
        The model takes its other extra parameters from ``meta["augment"]`` (sampled field
        rungs): the wall parameters then come from :attr:`current` (set by the solve loop).
    """

    lumen: Lumen
    nodes: tuple[int, ...]
    radii: NDArray[np.float64]
    length_scale: float
    energy_scale: float
    p_start: int
    g_start: int
    sampled: bool = False
    current: list[NDArray[np.float64]] = field(default_factory=list, repr=False)

    @property
    def n_params(self) -> int:
        """Number of wall parameters."""
        return len(self.nodes) * PIECE_PARAMS

    @property
    def n_rows(self) -> int:
        """Number of wall rows in g."""
        return len(self.nodes) * ROWS_PER_NODE

    def rows_of(self, j: int) -> slice:
        """The slice of g (and of ``lam_g``) holding the rows of constrained node ``j``."""
        start = self.g_start + ROWS_PER_NODE * j
        return slice(start, start + ROWS_PER_NODE)

    def table(self, j: int) -> NDArray[np.float64]:
        """Every piece's numbers for constrained node ``j`` (model lengths, shrunk by its
        radius), shape (len(lumen.pieces), PIECE_PARAMS)."""
        return self.lumen.piece_table(float(self.radii[j]), self.length_scale)

    def params(self, assignment: Sequence[int]) -> NDArray[np.float64]:
        """The wall parameters for ``assignment``, shape (n_params,)."""
        if len(assignment) != len(self.nodes):
            raise ValueError(f"assignment of {len(assignment)} nodes for {len(self.nodes)}")
        free = free_piece_params()
        parts = [free if k == FREE_PIECE else self.table(j)[k] for j, k in enumerate(assignment)]
        return np.concatenate(parts) if parts else np.zeros(0)

    def full(self, p_head: ArrayLike, assignment: Sequence[int]) -> NDArray[np.float64]:
        """The model's parameter vector: ``p_head`` (its own parameters) then the walls'."""
        head = np.asarray(p_head, dtype=float)[: self.p_start]
        return np.concatenate([head, self.params(assignment)])

    def set_current(self, assignment: Sequence[int]) -> None:
        """Make ``assignment`` the one a sampled model's ``augment`` appends."""
        self.current[:] = [self.params(assignment)]

    def distances(self, j: int, point_m: ArrayLike) -> NDArray[np.float64]:
        """Signed distances in m from constrained node ``j`` at ``point_m`` to the six
        boundaries of every piece, shape (6, len(pieces))."""
        q = np.asarray(point_m, dtype=float) / self.length_scale
        return self.length_scale * piece_distances(self.table(j), q)

    def all_distances(self, positions: ArrayLike) -> NDArray[np.float64]:
        """Signed distances in m from every constrained node (rows ``nodes`` of ``positions``,
        m) to the six boundaries of every piece, shape (len(nodes), 6, len(pieces))."""
        pos = np.asarray(positions, dtype=float)[list(self.nodes)] / self.length_scale
        out = np.empty((len(self.nodes), 6, len(self.lumen.pieces)))
        for r in np.unique(self.radii):
            sel = np.flatnonzero(self.radii == r)
            table = self.lumen.piece_table(float(r), self.length_scale)
            out[sel] = piece_distances(table, pos[sel])
        return self.length_scale * out

    def row_gradients(self, c: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """∂rows/∂q (6, 3) of a piece's numbers ``c`` at ``q`` (model lengths)."""
        return piece_gradients(c, q)

    def node_forces(
        self, positions: ArrayLike, lam_g: ArrayLike, assignment: Sequence[int]
    ) -> NDArray[np.float64]:
        """The wall's force in N on every constrained node, shape (len(nodes), 3): the rows
        through the node (within :data:`TOUCH_GAP`) that push (multiplier below
        −:data:`TOUCH_MULTIPLIER`); the others' multipliers are the solver's noise."""
        pos = np.asarray(positions, dtype=float)
        lam = np.asarray(lam_g, dtype=float)
        out = np.zeros((len(self.nodes), 3))
        rows = lam[self.g_start : self.g_start + self.n_rows].reshape(-1, ROWS_PER_NODE)
        for j in np.flatnonzero(np.any(rows < -TOUCH_MULTIPLIER, axis=1)):
            i, k = self.nodes[j], assignment[j]
            lj = rows[j]
            if k == FREE_PIECE:
                continue
            c = self.table(j)[k]
            q = pos[i] / self.length_scale
            gap = np.asarray(piece_rows(c, q), dtype=float)
            use = (lj < -TOUCH_MULTIPLIER) & (gap < TOUCH_GAP)
            if not np.any(use):
                continue
            grad = self.row_gradients(c, q)
            out[j] = -(self.energy_scale / self.length_scale) * (lj[use] @ grad[use])
        return out

    def contacts(
        self,
        positions: ArrayLike,
        lam_g: ArrayLike,
        assignment: Sequence[int],
        min_force: float = 0.0,
        forces: NDArray[np.float64] | None = None,
    ) -> list[Contact]:
        """The nodes a wall touches (:meth:`node_forces` not zero, above ``min_force`` N), in
        node order (``forces``: those node forces, when already computed)."""
        if forces is None:
            forces = self.node_forces(positions, lam_g, assignment)
        pieces = self.lumen.pieces
        out = []
        for j, (i, k) in enumerate(zip(self.nodes, assignment, strict=True)):
            f = forces[j]
            nf = float(np.linalg.norm(f))
            if k == FREE_PIECE or nf == 0.0 or nf <= min_force:
                continue
            out.append(Contact(int(i), pieces[k].branch, f))
        return out


def with_walls(
    model: SymbolicModel,
    lumen: Lumen,
    radii: ArrayLike,
    nodes: Sequence[int] | None = None,
) -> SymbolicModel:
    """``model`` with every node in ``nodes`` kept inside ``lumen`` (module doc).

    Parameters
    ----------
    model : SymbolicModel
        Any model (not a planar rung: its unknowns are not positions in space).
    lumen : Lumen
    radii : array_like
        Radius in m of every node, one per row of ``model.positions``
        (:func:`node_radii`).
    nodes : sequence of int or None
        Rows of ``model.positions`` to constrain; None: all but row 0 (the clamped base).

    Returns
    -------
    SymbolicModel
        Parameters ``[model.p, walls]``, constraints ``[model.g, wall rows >= 0]``;
        ``meta["walls"]`` is the :class:`Walls`.
    """
    if "to_spatial" in model.meta:
        raise InputError(
            "model.fidelity", f"a planar rung ({model.rung!r}) cannot be solved in a lumen"
        )
    n = int(model.positions.shape[0])
    rad = np.asarray(radii, dtype=float).ravel()
    if rad.shape != (n,):
        raise ValueError(f"radii: need {n} values (one per node), got {rad.shape}")
    idx = tuple(range(1, n)) if nodes is None else tuple(int(i) for i in nodes)
    if any(not 0 <= i < n for i in idx):
        raise ValueError(f"nodes: every index must be in 0..{n - 1}")
    scale = float(model.length_scale)
    pw = ca.SX.sym("walls", len(idx) * PIECE_PARAMS)
    rows: list[Any] = []
    for j, i in enumerate(idx):
        q = model.positions[i, :].T / scale
        c = pw[j * PIECE_PARAMS : (j + 1) * PIECE_PARAMS]
        rows.extend(piece_rows([c[k] for k in range(PIECE_PARAMS)], [q[0], q[1], q[2]]))
    n_p = int(model.p.numel())
    walls = Walls(
        lumen=lumen,
        nodes=idx,
        radii=rad[list(idx)],
        length_scale=scale,
        energy_scale=float(model.energy_scale),
        p_start=n_p,
        g_start=int(model.g.numel()),
        sampled=model.meta.get("augment") is not None,
    )
    n_rows = len(rows)
    meta = dict(model.meta)
    meta["walls"] = walls
    meta["axisymmetric"] = False  # walls break the rotation about the base axis
    inner_augment = model.meta.get("augment")
    if inner_augment is not None:

        def augment(p18: Any, x3: Any, exact: Any) -> NDArray[np.float64]:
            head = inner_augment(p18, x3, exact)
            tail = walls.current[0] if walls.current else walls.params([FREE_PIECE] * len(idx))
            return np.concatenate([head, tail])

        meta["augment"] = augment
    return replace(
        model,
        p=ca.vertcat(model.p, pw),
        g=ca.vertcat(model.g, *rows) if rows else model.g,
        lbg=np.concatenate([model.lbg, np.zeros(n_rows)]),
        ubg=np.concatenate([model.ubg, np.full(n_rows, np.inf)]),
        meta=meta,
    )
