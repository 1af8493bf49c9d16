"""Continuation: solve a sequence of loads, each from the previous shape, staying on one branch.

Equilibria are not unique, so a shape depends on the history of the loads (hysteresis,
snap-through). Each step starts from the previous shape and multipliers (IPOPT warm start). A
step whose shape moves more than ``jump_tol`` (in units of the model length, e.g. the sphere
diameter) is bisected in the loads; when the jump survives ``max_depth`` bisections the branch has
ended at a fold: the step is accepted and flagged as a snap.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..models.base import PARAM_SLICES
from ..results import Equilibrium
from .forward import ForwardSolver
from .threads import single_threaded

__all__ = ["ContinuationOptions", "continue_to", "interpolate_params", "slerp", "solve_path"]


@dataclass(frozen=True)
class ContinuationOptions:
    """Options of the continuation.

    Attributes
    ----------
    jump_tol : float
        Largest move of any sphere or node in one accepted solve, in model lengths.
    max_depth : int
        Bisections of one step before a remaining jump is called a snap (2**depth substeps).
    """

    jump_tol: float = 0.25
    max_depth: int = 6


def slerp(a: NDArray[np.float64], b: NDArray[np.float64], s: float) -> NDArray[np.float64]:
    """Interpolate two vectors: magnitude linearly, direction along the great circle."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if na == 0.0 or nb == 0.0:
        return (1.0 - s) * a + s * b
    ua, ub = a / na, b / nb
    c = float(np.clip(ua @ ub, -1.0, 1.0))
    if c > 1.0 - 1e-12:
        u = ua
    else:
        if c < -1.0 + 1e-12:  # antipodal: turn through any perpendicular
            perp = np.cross(ua, np.eye(3)[int(np.argmin(np.abs(ua)))])
            ub_eff, ang = perp / np.linalg.norm(perp), np.pi
            w = ub_eff
        else:
            ang = np.arccos(c)
            w = ub - c * ua
            w /= np.linalg.norm(w)
        u = np.cos(s * ang) * ua + np.sin(s * ang) * w
    return ((1.0 - s) * na + s * nb) * u


def interpolate_params(
    pa: NDArray[np.float64], pb: NDArray[np.float64], s: float
) -> NDArray[np.float64]:
    """Loads a fraction ``s`` of the way from ``pa`` to ``pb`` (parameter vectors).

    Field and magnet moment turn along great circles, positions and gravity move linearly; a
    magnet absent at one end (zero moment) is taken at the other end's position.
    """
    out = (1.0 - s) * pa + s * pb
    for key in ("field", "mag_mom", "base_dir"):
        sl = PARAM_SLICES[key]
        out[sl] = slerp(pa[sl], pb[sl], s)
    sl, mom = PARAM_SLICES["mag_pos"], PARAM_SLICES["mag_mom"]
    if not np.any(pa[mom]):
        out[sl] = pb[sl]
    elif not np.any(pb[mom]):
        out[sl] = pa[sl]
    return out


def _moved(a: Equilibrium, b: Equilibrium, length: float) -> float:
    return float(np.max(np.linalg.norm(a.positions - b.positions, axis=1))) / length


@single_threaded
def continue_to(
    solver: ForwardSolver,
    p_from: NDArray[np.float64],
    start: Equilibrium,
    p_to: NDArray[np.float64],
    options: ContinuationOptions | None = None,
) -> Equilibrium:
    """The equilibrium at loads ``p_to`` reached continuously from ``start`` (at ``p_from``).

    Every leg is solved from the previous leg's shape and multipliers and tested for stability,
    without the saddle escape. A leg is accepted when it converged to a stable shape that moved
    at most ``jump_tol``; otherwise its loads are bisected. At ``max_depth`` the branch has
    ended: an unstable result is escaped from (the chain snaps to the stable shape nearby), and
    the step is flagged as a snap when the shape jumped or escaped.
    """
    opts = options or ContinuationOptions()
    t0 = time.perf_counter()
    length = solver.model.length_scale
    state = {"solves": 0, "snap": False, "ended": False}

    def solve(p, eq, escape):
        state["solves"] += 1
        return solver.solve(p, eq.x, eq.lam_g, stability=True, escape=escape)

    def leg(pa, eq, pb, depth):
        sol = solve(pb, eq, False)
        if sol.success and sol.stable and _moved(sol, eq, length) <= opts.jump_tol:
            return sol
        if state["ended"]:  # no stable branch to follow any more: just carry on
            return sol
        if depth < opts.max_depth:
            pm = interpolate_params(pa, pb, 0.5)
            mid = leg(pa, eq, pm, depth + 1)
            if not mid.success:
                return sol if sol.success else mid
            return leg(pm, mid, pb, depth + 1)
        if sol.success and not sol.stable:  # the branch ends here: fall off it
            sol = solve(pb, eq, True)
            state["ended"] = not sol.stable
        if sol.success and (_moved(sol, eq, length) > opts.jump_tol or sol.escaped_saddle):
            state["snap"] = True
        return sol

    sol = leg(np.asarray(p_from, float), start, np.asarray(p_to, float), 0)
    if state["ended"] and sol.success and not sol.stable:
        sol = solve(p_to, sol, True)
        state["snap"] = state["snap"] or sol.escaped_saddle
    return replace(
        sol, snap=state["snap"], substeps=state["solves"], solve_time_s=time.perf_counter() - t0
    )


@single_threaded
def solve_path(
    solver: ForwardSolver,
    params: Sequence[NDArray[np.float64]],
    options: ContinuationOptions | None = None,
    start: Equilibrium | None = None,
) -> list[Equilibrium]:
    """Solve loads ``params`` in order: the first cold from straight (or from ``start``, taken
    as the equilibrium at ``params[0]``'s predecessor), each next one by :func:`continue_to`."""
    out: list[Equilibrium] = []
    prev_p = None
    prev = start
    for p in params:
        p = np.asarray(p, dtype=float)
        if prev is None:
            eq = solver.solve(p)
        else:
            eq = continue_to(solver, p if prev_p is None else prev_p, prev, p, options)
        out.append(eq)
        prev, prev_p = eq, p
    return out
