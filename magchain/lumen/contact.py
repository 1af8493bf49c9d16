"""Solving in a lumen: which convex piece holds each node, re-checked after every solve.

The free region of a node is a union of convex pieces (:mod:`magchain.lumen.geometry`), not
convex. Each solve keeps every constrained node inside one piece given as parameters
(:mod:`magchain.lumen.walls`), so the NLP is smooth and every shape it returns lies inside the
lumen (to the solver's feasibility tolerance). The pieces are then re-checked:

The rule
--------
After a solve, for every node, let F be the wall's force on it (from its rows' multipliers) and
P the pieces that contain its centre.

1. A node that no wall touches (F = 0) moves to the piece of P that holds it most deeply (when
   that is deeper than its own by :data:`HYSTERESIS` of the lumen's half-opening): the solution
   does not change, only where the next step starts.
2. A node a wall touches is *held by a boundary that is not there* when, for some other piece Q
   of P, F is not a non-negative combination of the inward normals of Q's boundaries through the
   node (a cone test, non-negative least squares): in Q the node could move on and lower the
   energy (a bisecting plane between two segments, the side wall of a channel where a branch
   leaves it, a plane past the outer corner of a bend). It moves to the Q where the test fails
   most, and the shape is solved again from the solution, at the same loads.
3. Repeat until no node moves (at most ``max_rounds`` solves).

When no node moves, the shape is a KKT point of the problem with the true, non-convex free
region: at every node, the wall force lies in the normal cone of every piece that contains it,
i.e. in the normal cone of their union. Where pieces overlap (every bend, junction and the
entrance has a joint piece that holds the whole corner), a node passes from one piece to the next
without ever leaving the lumen, so continuation is not dragged through corners.

Limits: only nodes are kept inside (a rod's straight segment between two nodes may cut a corner
by up to ℓ²/(8R) on a bend of radius R); a node that starts outside every piece (a straight
robot across a bend at the first solve) is given the piece nearest to it, and the solve pulls it
in; a node that would have to cross two pieces in one step is moved one piece per round.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..results import Equilibrium
from ..solve.continuation import ContinuationOptions, continue_to
from .geometry import FREE_PIECE
from .walls import Assignment, Walls

__all__ = ["HYSTERESIS", "LumenStepper", "reassign"]

HYSTERESIS = 0.05
"""How much deeper (a fraction of the lumen's narrowest half-opening) another piece must hold a
free node before it moves there."""
INSIDE_TOL = 1e-6
"""A piece contains a node when the node is at most this far outside it (model lengths)."""
ACTIVE_TOL = 1e-6
"""A piece's boundary passes through a node when it is at most this far from it (model lengths)."""
CONE_TOL = 1e-6
"""Relative residual of the cone test above which a wall force is not held by a piece."""


def _held_elsewhere(
    walls: Walls,
    j: int,
    q_m: NDArray[np.float64],
    force: NDArray[np.float64],
    cand: list[int],
    dist: NDArray[np.float64],
) -> tuple[int, float]:
    """The candidate piece where the force ``force`` on node ``j`` at ``q_m`` fails the cone
    test most, and by how much (-1, 0 when it passes everywhere); ``dist`` (6, pieces) the
    node's distances in model lengths."""
    from scipy.optimize import nnls  # only when a node touches a wall near another piece

    scale = walls.length_scale
    table = walls.table(j)
    f = force / np.linalg.norm(force)
    best, worst = -1, CONE_TOL
    for k in cand:
        act = np.flatnonzero(dist[:, k] < ACTIVE_TOL)
        if act.size == 0:
            res = 1.0
        else:
            grad = walls.row_gradients(table[k], q_m / scale)[act]
            nrm = np.linalg.norm(grad, axis=1)
            keep = nrm > 1e-12
            if not np.any(keep):
                res = 1.0
            else:
                normals = grad[keep] / nrm[keep, None]
                if float(np.max(normals @ f)) >= 1.0 - 0.5 * CONE_TOL**2:
                    res = 0.0  # along one of the normals (one wall, the common case)
                else:
                    res = float(nnls(normals.T, f)[1])
        if res > worst:
            best, worst = k, res
    return best, worst


def reassign(
    walls: Walls,
    positions: NDArray[np.float64],
    lam_g: NDArray[np.float64],
    assignment: Assignment,
    forces: NDArray[np.float64] | None = None,
) -> tuple[Assignment, bool]:
    """The rule of the module doc applied once to a solved shape (``forces``: the wall forces
    of :meth:`Walls.node_forces` there, when already computed).

    Returns
    -------
    assignment : tuple of int
        The new piece of every constrained node.
    resolve : bool
        Some node a wall touches moved (the shape must be solved again).
    """
    pos = np.asarray(positions, dtype=float)
    if forces is None:
        forces = walls.node_forces(pos, lam_g, assignment)
    margin = HYSTERESIS * 0.5 * walls.lumen.opening() / walls.length_scale
    new = list(assignment)
    resolve = False
    dist_all = walls.all_distances(pos) / walls.length_scale
    depths = np.min(dist_all, axis=1)
    best_all = np.argmax(depths, axis=1)
    touching = np.any(forces != 0.0, axis=1)
    for j, i in enumerate(walls.nodes):
        cur = assignment[j]
        if cur == FREE_PIECE:
            continue
        depth = depths[j]
        if not touching[j]:
            best = int(best_all[j])
            if depth[best] > depth[cur] + margin:
                new[j] = best
            continue
        cand = [k for k in np.flatnonzero(depth >= -INSIDE_TOL) if k != cur]
        if not cand:
            continue
        cand_k = [int(c) for c in cand]
        k, _ = _held_elsewhere(walls, j, pos[i], forces[j], cand_k, dist_all[j])
        if k >= 0:
            new[j] = k
            resolve = True
    return tuple(new), resolve


def initial_assignment(walls: Walls, positions: NDArray[np.float64]) -> Assignment:
    """Every constrained node in the piece that holds it most deeply (nearest, if outside all)."""
    depth = np.min(walls.all_distances(positions), axis=1)
    return tuple(int(k) for k in np.argmax(depth, axis=1))


class LumenStepper:
    """Solves of one walled model in a lumen, keeping each node's piece (module doc).

    Parameters
    ----------
    solver : Method
        Any method on a model returned by :func:`magchain.lumen.walls.with_walls` (or a
        :class:`magchain.scenes.ladder.RungSolver` around one, for the sampled-field rungs).
    walls : Walls
        That model's ``meta["walls"]``.
    continuation : ContinuationOptions or None
    max_rounds : int
        Most re-solves per step after pieces change.

    Attributes
    ----------
    assignment : tuple of int or None
        The piece of every constrained node for the last solve (None before the first).
    rounds : int
        Re-solves of the last step.
    """

    def __init__(
        self,
        solver: Any,
        walls: Walls,
        continuation: ContinuationOptions | None = None,
        max_rounds: int = 8,
    ) -> None:
        self.solver = solver
        self.walls = walls
        self.continuation = continuation
        self.max_rounds = max_rounds
        self.assignment: Assignment | None = None
        self.rounds = 0

    def params(self, p_head: NDArray[np.float64]) -> NDArray[np.float64]:
        """The parameter vector the solver takes for the model's own parameters ``p_head`` and
        the current assignment."""
        assert self.assignment is not None
        if self.walls.sampled:  # the RungSolver appends them through augment
            self.walls.set_current(self.assignment)
            return np.asarray(p_head, dtype=float)
        return self.walls.full(p_head, self.assignment)

    def _positions(self, x: NDArray[np.float64], p_head: NDArray[np.float64]) -> NDArray:
        if self.assignment is None:
            self.assignment = tuple([FREE_PIECE] * len(self.walls.nodes))
        return np.asarray(self.solver.evaluate(x, self.params(p_head))["positions"], float)

    def first(
        self,
        p_head: NDArray[np.float64],
        x0: NDArray[np.float64] | None = None,
        lam_g0: NDArray[np.float64] | None = None,
        assignment: Assignment | None = None,
    ) -> Equilibrium:
        """Solve at ``p_head`` from ``x0`` (None: the straight robot), pieces from
        ``assignment`` or else from the start shape; then the reassignment rounds."""
        p_head = np.asarray(p_head, dtype=float)
        x = self.solver.initial(p_head) if x0 is None else np.asarray(x0, dtype=float)
        if assignment is None:
            assignment = initial_assignment(self.walls, self._positions(x, p_head))
        self.assignment = tuple(assignment)
        eq = self.solver.solve(self.params(p_head), x, lam_g0)
        return self._settle(p_head, eq, 0)

    def step(
        self,
        p_from: NDArray[np.float64],
        start: Equilibrium,
        p_to: NDArray[np.float64],
    ) -> Equilibrium:
        """Continue from ``start`` (solved at ``p_from``, the current assignment) to ``p_to``
        (:func:`magchain.solve.continuation.continue_to`), then the reassignment rounds."""
        if self.assignment is None:
            self.assignment = initial_assignment(self.walls, start.positions)
        pa = self.params(np.asarray(p_from, dtype=float))
        pb = self.params(np.asarray(p_to, dtype=float))
        eq = continue_to(self.solver, pa, start, pb, self.continuation)
        return self._settle(np.asarray(p_to, dtype=float), eq, eq.substeps)

    def _settle(self, p_head: NDArray[np.float64], eq: Equilibrium, substeps: int) -> Equilibrium:
        t0 = eq.solve_time_s
        extra_time = 0.0
        self.rounds = 0
        assert self.assignment is not None
        forces = None
        while eq.success and self.rounds < self.max_rounds:
            forces = self.walls.node_forces(eq.positions, eq.lam_g, self.assignment)
            new, resolve = reassign(self.walls, eq.positions, eq.lam_g, self.assignment, forces)
            if new == self.assignment:
                break
            forces = None
            previous = self.assignment
            lam = np.array(eq.lam_g, dtype=float)
            for j, (a, b) in enumerate(zip(self.assignment, new, strict=True)):
                if a != b:
                    lam[self.walls.rows_of(j)] = 0.0
            self.assignment = new
            if not resolve:
                eq = replace(eq, lam_g=lam)
                break
            self.rounds += 1
            nxt = self.solver.solve(self.params(p_head), eq.x, lam)
            extra_time += nxt.solve_time_s
            if not nxt.success:  # keep the solved shape and its pieces (held, but inside)
                self.assignment = previous
                break
            eq = nxt
        contacts = self.walls.contacts(eq.positions, eq.lam_g, self.assignment, forces=forces)
        extra = {**eq.extra, "contacts": [c.json() for c in contacts]}
        return replace(
            eq,
            extra=extra,
            substeps=max(substeps, 1) + self.rounds,
            solve_time_s=t0 + extra_time,
        )
