"""The planner: plans magnet poses for one robot with either method, and trajectories."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..solve.threads import single_threaded
from ..validate import vector3
from .kkt import KKTMethod
from .outer import OuterMethod
from .problem import PlanState, Pose, TargetPlan, plan_in_turn

__all__ = ["Planner"]


class Planner(OuterMethod, KKTMethod):
    """Plans magnet poses for one robot, base and environment (field, gravity, magnet).

    Parameters
    ----------
    solver : ForwardSolver
        The forward solver of the robot's model (e.g. from
        :func:`magchain.scenes.solvers.solver_for`).
    base : Base
    environment : Environment
        Loads; its magnet (required) gives the magnet's size, moment and starting pose.
    constraints : PlanConstraints
    options : PlanOptions or None
    """

    # -- public ---------------------------------------------------------------------------
    @single_threaded
    def plan(
        self,
        target: Sequence[float] | NDArray[np.float64],
        start: PlanState | None = None,
    ) -> TargetPlan:
        """Plan the magnet pose that brings the tip to ``target`` (m, world frame).

        Parameters
        ----------
        target : array-like, shape (3,)
            Tip target in m.
        start : PlanState or None
            Where the magnet and the chain start (:meth:`start_state`, or a previous result's
            :attr:`TargetPlan.state`); None: the environment's magnet pose and its equilibrium
            solved from straight.
        """
        t0 = time.perf_counter()
        target = np.asarray(vector3("target", target), dtype=float)
        self._solves, self._clear = 0, np.inf
        if start is None:
            start = self.start_state()
        self._check_start(start)
        o, c = self.options, self.constraints
        self._clear = c.clearance(start.eq.positions, start.pose.position)
        path: list[Pose] = [start.pose]
        q0 = start.pose
        repaired = snap = False
        realized = True
        st = start
        if not start.eq.success:
            planned_tip, iterations, message = start.eq.tip, 0, "no equilibrium at the start"
        elif o.method == "outer":
            st, iterations, message = self._outer(start, target, q0, path, o.max_iter)
            if o.restarts > 0 and self._error(st, target) > c.tolerance:
                st, path, more, message = self._restart(start, target, q0, st, path, message)
                iterations += more
            planned_tip = st.eq.tip
        else:
            st, planned_tip, iterations, snap, realized, message = self._plan_kkt(
                start, target, q0, path
            )
            if o.repair and (not realized or self._error(st, target) > c.tolerance):
                st, more, why = self._outer(st, target, q0, path, o.max_iter)
                iterations += more
                repaired, realized = True, True
                message = f"{message}; repaired by outer iterations: {why}"
        err = self._error(st, target)
        if not st.eq.success or not realized:
            status = "failed"
        elif err <= c.tolerance and st.eq.stable:
            status = "reached"
        else:
            status = "unreachable"
        return TargetPlan(
            status=status,
            target=target,
            tip=st.eq.tip,
            tip_error=err,
            pose=st.pose,
            path=tuple(path),
            equilibrium=st.eq,
            stable=bool(st.eq.stable),
            solve_time_s=time.perf_counter() - t0,
            method=o.method,
            iterations=int(iterations),
            forward_solves=self._solves,
            planned_tip=np.asarray(planned_tip, dtype=float),
            repaired=repaired,
            snap=snap,
            clearance=float(self._clear),
            message=message,
            state=st,
        )

    def plan_trajectory(
        self,
        targets: Sequence[Sequence[float]] | NDArray[np.float64],
        start: PlanState | None = None,
    ) -> list[TargetPlan]:
        """Plan ``targets`` (shape (k, 3), m) in order, each from the previous pose and shape."""
        return plan_in_turn(self.plan, targets, start)
