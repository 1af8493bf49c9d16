"""Planning for the exact field of the magnet: plan on the dipole model, correct on the exact one.

The planner (:class:`magchain.plan.planner.Planner`) needs the tip's derivatives with respect
to the magnet pose, which the symbolic point-dipole model gives and the sampled exact cylinder
field (rung ``exact``) does not. Near a large magnet the dipole model is off by a few per cent
(2 % at the validation chain, which moves its tip by 0.2–0.3 mm, more than the 0.1 mm a plan must
reach), so a plan on the dipole model alone is not reached in reality. :class:`ExactFieldPlanner`
closes the gap by *defect correction*:

1. plan the pose for an aim point a₀ = target − d₀ on the dipole model, from the starting pose,
   where d₀ is the start pose's *defect*, its exact-field tip less its dipole tip (along a
   trajectory: the correction the previous point ended with; ``PlanOptions.carry_defect``,
   default True; False aims at the target, a₀ = target);
2. realize it on the exact field: move the magnet along the planned path of poses (at most
   :data:`MAX_LEGS` legs of it) and solve each pose's exact-field equilibrium from the previous
   one (continuation, which subdivides a leg that moves the shape too far);
3. if the realized tip t_k misses the target by more than the tolerance, shift the aim by the
   miss, a_{k+1} = a_k − (t_k − target), and plan again; up to :data:`MAX_CORRECTIONS` times,
   and only while the dipole model reaches its aim (an unreachable target gets the exact-field
   realization of the best pose found, and no corrections).

The difference between the two models changes slowly with the pose, so each correction shrinks
the miss by about the relative difference of the two models' tip sensitivities: a few per cent
far from the magnet (one or two corrections reach 0.1 mm), some tens of per cent with the chain
one magnet diameter from it, where the dipole field is 20–30 % off. ``tip``, ``shape``,
``stable`` and ``status`` of the result are those of the exact-field equilibrium realized
along the path; ``planned_tip`` is the dipole model's prediction at the planned pose.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..results import Equilibrium
from ..solve.continuation import continue_to
from ..validate import vector3
from .planner import Planner
from .problem import PlanState, Pose, TargetPlan, plan_in_turn

__all__ = ["MAX_CORRECTIONS", "ExactFieldPlanner", "ExactStart"]

MAX_CORRECTIONS = 5
"""Re-plans with a shifted aim before the best realized pose is returned as it is."""
MAX_LEGS = 6
"""Legs of the planned path the exact-field realization follows (the continuation subdivides
each where the shape lands more than a quarter diameter from its tangent prediction)."""
FAR = 10.0
"""A dipole plan that ends more than this many tolerances from its aim has found the target out
of reach: its pose is realized, not corrected."""


@dataclass(frozen=True)
class ExactStart:
    """Where a plan starts: the dipole model's state (for planning) and the exact-field
    equilibrium at the same pose (for realizing)."""

    planning: PlanState
    exact: Equilibrium

    @property
    def equilibrium(self) -> Equilibrium:
        """The chain's exact-field equilibrium at this pose (``exact``)."""
        return self.exact


def _decimate(path: Sequence[Pose], legs: int = MAX_LEGS) -> list[Pose]:
    """At most ``legs`` + 1 poses of ``path``, evenly spread, first and last kept (the
    continuation between them subdivides where the shape moves too far)."""
    if len(path) <= legs + 1:
        return list(path)
    idx = np.unique(np.round(np.linspace(0, len(path) - 1, legs + 1)).astype(int))
    return [path[i] for i in idx]


class ExactFieldPlanner:
    """Plans with ``planner`` (dipole model) and realizes on ``exact`` (the exact-field solver of
    the same robot, :func:`magchain.scenes.ladder.rung_solver` at rung ``exact``).

    The interface and the results are :class:`~magchain.plan.planner.Planner`'s:
    :meth:`start_state`, :meth:`plan` and :meth:`plan_trajectory` return the same types; the
    states passed between them (``TargetPlan.state``) are :class:`ExactStart`.
    """

    def __init__(self, planner: Planner, exact: Any, max_corrections: int = MAX_CORRECTIONS):
        self.planner = planner
        self.exact = exact
        self.max_corrections = int(max_corrections)
        self.constraints = planner.constraints
        self.options = planner.options

    def start_state(self) -> ExactStart:
        """The starting pose's equilibrium on both models, each solved from straight."""
        st = self.planner.start_state()
        return ExactStart(st, self.exact.solve(st.p))

    def realize(
        self, start: Equilibrium, path: Sequence[Pose]
    ) -> tuple[Equilibrium, bool, float, int]:
        """The exact-field equilibrium at the end of ``path``, each pose solved from the previous
        one; with the snap flag, the least clearance along the way (m) and the solves used."""
        eq, snap, solves = start, False, 0
        clear = self.constraints.clearance(start.positions, path[0].position)
        for a, b in itertools.pairwise(path):
            pa, pb = self.planner.params(a), self.planner.params(b)
            eq = continue_to(self.exact, pa, eq, pb)
            solves += eq.substeps
            snap = snap or eq.snap
            if not eq.success:
                break
            clear = min(clear, self.constraints.clearance(eq.positions, b.position))
        return eq, snap, clear, solves

    def plan(
        self, target: Sequence[float] | NDArray[np.float64], start: ExactStart | None = None
    ) -> TargetPlan:
        """Plan ``target`` (m) from ``start`` (default: :meth:`start_state`).

        Returns the result: its tip, shape, stability and status those of the exact field, its
        ``corrections`` the number of aim corrections made, its ``state`` where the next plan
        starts.
        """
        t0 = time.perf_counter()
        target = np.asarray(vector3("target", target), dtype=float)
        start = start or self.start_state()
        tol = self.constraints.tolerance
        aim = target.copy()
        defect = start.exact.tip - start.planning.eq.tip  # where the start pose ended
        if self.options.carry_defect and start.exact.stable and np.all(np.isfinite(defect)):
            aim -= defect  # (not from an unstable shape, which is on no branch to follow)
        best: tuple[float, TargetPlan, Equilibrium, bool, float] | None = None
        solves = corrections = 0
        last: tuple[Equilibrium, Pose] | None = None
        prev: TargetPlan | None = None
        for k in range(self.max_corrections + 1):
            if prev is None or prev.state is None:
                res = self.planner.plan(aim, start.planning)
            else:  # a correction: on from the last plan's pose and shape, the path extended
                more = self.planner.plan(aim, prev.state)
                res = replace(
                    more,
                    path=prev.path + more.path[1:],
                    iterations=prev.iterations + more.iterations,
                )
            solves += res.forward_solves
            prev = res
            if res.status == "failed":
                break
            if last is None:  # along the path, from the start
                eq, snap, clear, n = self.realize(start.exact, _decimate(res.path))
            else:  # a correction moves the pose a little: on from the last realized shape
                eq, snap2, clear2, n = self.realize(last[0], [last[1], res.pose])
                snap, clear = snap or snap2, min(clear, clear2)
            solves += n
            last = (eq, res.pose)
            if not eq.success:
                break
            err = float(np.linalg.norm(eq.tip - target))
            improved = best is None or err < best[0]
            if improved:
                best = (err, res, eq, snap, clear)
                corrections = k
            if err <= tol and eq.stable:
                break
            if res.tip_error > FAR * tol or not improved:
                break  # the dipole model is far from its aim (out of reach), or no progress
            aim = aim - (eq.tip - target)
        if best is None:  # nothing realized: report the dipole plan as it failed
            return replace(
                res,
                target=target,
                solve_time_s=time.perf_counter() - t0,
                corrections=0,
                state=start,
            )
        err, res, eq, snap, clear = best
        if not eq.stable:
            status = "failed" if snap else "unreachable"
        elif err <= tol:
            status = "reached"
        else:
            status = "unreachable"
        message = res.message
        if corrections:
            message += f"; exact field: {corrections} aim correction(s)"
        nxt = ExactStart(res.state, eq) if res.state is not None else start
        return replace(
            res,
            status=status,
            target=target,
            tip=eq.tip,
            tip_error=err,
            equilibrium=eq,
            stable=bool(eq.stable),
            solve_time_s=time.perf_counter() - t0,
            forward_solves=solves,
            planned_tip=res.planned_tip,
            snap=res.snap or snap,
            clearance=float(clear),
            message=message,
            corrections=corrections,
            state=nxt,
        )

    def plan_trajectory(
        self,
        targets: Sequence[Sequence[float]] | NDArray[np.float64],
        start: ExactStart | None = None,
    ) -> list[TargetPlan]:
        """Plan ``targets`` (shape (k, 3), m) in order, each from the previous pose and shapes."""
        return plan_in_turn(self.plan, targets, start or self.start_state())
