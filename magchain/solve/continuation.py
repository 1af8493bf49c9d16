"""Continuation: solve a sequence of loads, each from the previous shape, staying on one branch.

Equilibria are not unique, so a shape depends on the history of the loads (hysteresis,
snap-through). Each leg of a step starts from the tangent prediction of the previous shape
(:meth:`magchain.solve.forward.ForwardSolver.predict`: its first-order move under the change of
the loads) and its multipliers. A leg whose shape lands more than ``jump_tol`` (in units of the
model length, e.g. the sphere diameter) from the prediction is subdivided in the loads: on a
smooth branch the distance shrinks as the square of the leg, across a fold it does not. When the
jump survives down to legs of ``2**-max_depth`` of the step, the leg is solved once more from
the previous shape itself (no prediction, the move measured from that shape); a jump that
remains there is the end of the branch at a fold: the step is accepted and flagged as a snap,
and the rest of the step is continued without the prediction.
With the solver option ``newton_subdivide``, a leg the Newton method gives up on is subdivided
the same way, and only the shortest legs go to IPOPT.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..models.base import PARAM_SLICES
from ..results import Equilibrium, updated
from .forward import GAVE_UP_STATUS, ForwardSolver
from .threads import single_threaded

__all__ = ["ContinuationOptions", "continue_to", "interpolate_params", "slerp", "solve_path"]


@dataclass(frozen=True)
class ContinuationOptions:
    """Options of the continuation.

    Attributes
    ----------
    jump_tol : float
        Largest distance of any sphere or node from where the prediction put it, in one
        accepted solve, in model lengths (without the prediction: its largest move).
    max_depth : int
        The shortest leg is ``2**-max_depth`` of a step; a jump that remains over a leg that
        short is a snap.
    predict : bool
        Start each leg from the tangent prediction (module doc); False: from the previous
        shape, every leg limited to a move of ``jump_tol`` (many more legs on long chains).
    eigenvalue : bool
        Compute every step's smallest reduced-Hessian eigenvalue (``Equilibrium.
        min_eigenvalue``); False: a step whose stability the Cholesky certificate proved keeps
        that verdict with the eigenvalue NaN (:mod:`magchain.solve.stability`; a study that
        needs only the verdicts saves the full test, a null space and an eigensolver), and a
        method with a compiled leg (:meth:`magchain.solve.newton.NewtonSolver.compiled_leg`)
        proves it in the same call as the leg: the same shapes, bit for bit.
    """

    jump_tol: float = 0.25
    max_depth: int = 6
    predict: bool = True
    eigenvalue: bool = True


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


def _moved(a: NDArray[np.float64], b: NDArray[np.float64], length: float) -> float:
    """The largest distance between corresponding rows of two position arrays, in lengths."""
    return float(np.max(np.linalg.norm(a - b, axis=1))) / length


@single_threaded
def continue_to(
    solver: ForwardSolver,
    p_from: NDArray[np.float64],
    start: Equilibrium,
    p_to: NDArray[np.float64],
    options: ContinuationOptions | None = None,
) -> Equilibrium:
    """The equilibrium at loads ``p_to`` reached continuously from ``start`` (at ``p_from``).

    Every leg is solved from the tangent prediction of the previous leg's shape and multipliers
    (``options.predict``) and tested for stability (a certificate suffices,
    :mod:`magchain.solve.stability`; the result's eigenvalue is computed at the end unless
    ``options.eigenvalue`` is False), without
    the saddle escape. A leg is accepted when it converged to a stable shape at most
    ``jump_tol`` from the prediction; otherwise it is subdivided: into two when it failed or
    ended on an unstable point, and into about ``sqrt(distance / jump_tol)`` equal parts when
    it converged to a stable shape too far from the prediction (on a smooth branch the distance
    is close to quadratic in the leg, so one subdivision usually suffices). No leg is shorter
    than ``2**-max_depth`` of the step; a leg that short is solved once more from the previous
    shape (without the prediction, which is poor next to a fold), accepted when it moved at
    most ``jump_tol``. One that still fails has reached the end of the branch: an unstable
    result is escaped from (the chain snaps to the stable shape nearby), and the step is
    flagged as a snap when the shape escaped, or moved more than ``jump_tol`` and more than
    twice what the enclosing leg's move predicted for a leg of its length (on a smooth branch
    the move shrinks with the leg; across a fold it does not). After a snap, the rest of the
    step is continued from the previous shapes, without the prediction. IPOPT never starts
    from a prediction: a leg Newton's method gives up on from one is subdivided, and at the
    shortest length solved from the previous shape. From a ``start`` that did not converge
    (``success`` False: not an equilibrium, its multipliers those of a solve that stopped)
    there is no branch to follow: the step is one solve at ``p_to`` from its shape.
    """
    opts = options or ContinuationOptions()
    t0 = time.perf_counter()
    if not start.success:  # not an equilibrium: no branch to follow, no multipliers to trust
        sol = solver.solve(np.asarray(p_to, float), start.x)
        return updated(sol, substeps=1, solve_time_s=time.perf_counter() - t0)
    length = solver.model.length_scale
    pa0, pb0 = np.asarray(p_from, float), np.asarray(p_to, float)
    min_span = 2.0**-opts.max_depth
    state = {"solves": 0, "snap": False, "ended": False}

    # a method with a tangent prediction (ForwardSolver.predict, or a wrapper's, with the
    # positions it aims at); a leg the method's own solve gives up on from a prediction is
    # subdivided (the prediction is poor), not handed to IPOPT
    predict = opts.predict and callable(getattr(solver, "predict", None))
    # a leg accepted at once, in one compiled call where the method has one
    compiled = getattr(solver, "compiled_leg", None) if predict else None
    newton_first = bool(getattr(getattr(solver, "options", None), "newton_subdivide", False))

    def loads(s):
        return pa0 if s <= 0.0 else pb0 if s >= 1.0 else interpolate_params(pa0, pb0, s)

    def solve(s, x0, lam0, escape, fallback=True):
        state["solves"] += 1
        kw = {} if fallback else {"fallback": False}
        return solver.solve(loads(s), x0, lam0, stability=True, escape=escape, certify=True, **kw)

    def by_ipopt(sb, eq, sol):
        """``sol``, or where the method's own solve gave up on it, the leg solved at once from
        ``eq`` with IPOPT as its fallback."""
        return solve(sb, eq.x, eq.lam_g, False) if sol.status == GAVE_UP_STATUS else sol

    def attempt(sa, eq, sb, use, fallback):
        """The leg's solve, its move from ``eq`` and its distance from the prediction (the
        move, without one), both inf when it failed."""
        pa, pb = loads(sa), loads(sb)
        if use and compiled is not None:
            sol = compiled(pa, eq, pb, opts.jump_tol, not opts.eigenvalue)
            if sol is not None:  # accepted: its move from eq is not needed
                state["solves"] += 1
                return sol, np.nan, 0.0
        pred = solver.predict(eq.x, eq.lam_g, pa, pb) if use else None
        x0, lam0 = (eq.x, eq.lam_g) if pred is None else pred
        sol = solve(sb, x0, lam0, False, fallback)
        if not sol.success:
            return sol, np.inf, np.inf
        moved = _moved(sol.positions, eq.positions, length)
        if pred is None:
            return sol, moved, moved
        return sol, moved, _moved(sol.positions, solver.positions(pred[0], pb), length)

    def parts(sol, off, predicted, span):
        most = int(np.floor(span / min_span + 1e-9))
        if most < 2:
            return most
        if not (sol.success and sol.stable):
            return 2
        ratio = 1.25 * off / opts.jump_tol
        want = int(np.ceil(np.sqrt(ratio) if predicted else ratio))
        return max(2, min(want, most))

    def accepted(sol, off):
        return sol.success and sol.stable and off <= opts.jump_tol

    def leg(sa, eq, sb, rate):
        divisible = sb - sa >= 2.0 * min_span - 1e-12
        # after a snap the rest of the step follows the new branch from the previous shape: the
        # shape the chain fell to is where predictions (and Newton from them) fare worst
        use = predict and not state["snap"]
        # IPOPT never starts from a prediction: where Newton gives up on one, the prediction
        # is poor (next to a fold), and IPOPT from it can take its whole budget
        fallback = not use and not (newton_first and divisible)
        sol, moved, off = attempt(sa, eq, sb, use, fallback)
        if accepted(sol, off):
            return sol
        if state["ended"]:  # no stable branch to follow any more: just carry on
            return by_ipopt(sb, eq, sol)
        m = parts(sol, off, use, sb - sa)
        if m >= 2:
            sub_rate = moved / (sb - sa) if sol.success and sol.stable else None
            cur, step = eq, (sb - sa) / m
            for k in range(1, m + 1):
                nxt = leg(sa + (k - 1) * step, cur, sb if k == m else sa + k * step, sub_rate)
                if not nxt.success:  # the whole leg at once, by IPOPT where Newton gave up
                    sol = by_ipopt(sb, eq, sol)
                    return sol if sol.success else nxt
                cur = nxt
            return cur
        if use:  # the shortest leg: once more from the previous shape itself
            sol, moved, off = attempt(sa, eq, sb, False, True)
            if accepted(sol, off):
                return sol
        if sol.success and not sol.stable:  # the branch ends here: fall off it
            fell = solve(sb, eq.x, eq.lam_g, True)
            if fell.success:
                sol, moved = fell, _moved(fell.positions, eq.positions, length)
            state["ended"] = not sol.stable
        # a jump: more than jump_tol, and more than twice what the smooth branch predicted (when
        # the enclosing leg converged to a stable shape, so that it predicts anything)
        smooth = 0.0 if rate is None else 2.0 * rate * (sb - sa)
        if sol.success and (moved > max(opts.jump_tol, smooth) or sol.escaped_saddle):
            state["snap"] = True
        return sol

    sol = leg(0.0, start, 1.0, None)
    if state["ended"]:  # the branch ended on the way: the chain fell off it
        if sol.success and not sol.stable:
            fell = solve(1.0, sol.x, sol.lam_g, True)
            sol = fell if fell.success else sol
        state["snap"] = True
    if opts.eigenvalue and sol.success and sol.stable and np.isnan(sol.min_eigenvalue):
        verdict = solver.stability(sol.x, pb0, sol.lam_g)
        sol = updated(sol, stable=verdict.stable, min_eigenvalue=verdict.min_eigenvalue)
    return updated(
        sol, snap=state["snap"], substeps=state["solves"], solve_time_s=time.perf_counter() - t0
    )


@single_threaded
def solve_path(
    solver: ForwardSolver,
    params: Sequence[NDArray[np.float64]],
    options: ContinuationOptions | None = None,
    first: Equilibrium | None = None,
    until: Callable[[int, Equilibrium], bool] | None = None,
    restart: Sequence[bool] | None = None,
) -> list[Equilibrium]:
    """Solve loads ``params`` in order: the first cold from straight (or ``first``, its
    equilibrium already solved), each next one by :func:`continue_to` from the previous.

    ``until(i, eq)`` is called with each step's index and equilibrium; when it returns True the
    path stops there, and the list is shorter than ``params``. ``restart[i]`` True: step ``i``
    (> 0) begins a new sequence, solved cold from the straight robot.
    """
    params = [np.asarray(p, dtype=float) for p in params]
    out = [solver.solve(params[0]) if first is None else first]
    if until is not None and until(0, out[0]):
        return out
    for i, (a, b) in enumerate(itertools.pairwise(params), start=1):
        if restart is not None and restart[i]:
            out.append(solver.solve(b))
        else:
            out.append(continue_to(solver, a, out[-1], b, options))
        if until is not None and until(i, out[-1]):
            break
    return out
