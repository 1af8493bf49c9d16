"""What both planning methods share: the states of a magnet pose and continuous steps along
a magnet path (each equilibrium continued from the previous one)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import InputError
from ..models.base import PARAM_SLICES, pack_params
from ..results import Equilibrium, updated
from ..scene import Base, Environment
from ..solve.forward import ForwardSolver
from ..solve.threads import single_threaded
from .blocks import interpolate_pose, qp_for, sensitivity_for, step_solver_for
from .problem import PlanConstraints, PlanOptions, PlanState, Pose

__all__ = ["PlannerBase"]

_POS, _MOM = PARAM_SLICES["mag_pos"], PARAM_SLICES["mag_mom"]


class PlannerBase:
    """A planner's robot, loads and constraints, its states, and continuous steps of the
    magnet pose (the part both methods share; :class:`magchain.plan.planner.Planner`)."""

    def __init__(
        self,
        solver: ForwardSolver,
        base: Base,
        environment: Environment,
        constraints: PlanConstraints,
        options: PlanOptions | None = None,
    ) -> None:
        if environment.magnet is None:
            raise InputError("magnet", "planning needs an external magnet ([magnet] table)")
        self.solver = solver
        self.model = solver.model
        self.base = base
        self.environment = environment
        self.magnet = environment.magnet
        self.constraints = constraints
        self.options = options or PlanOptions()
        self.length = float(self.options.pose_length or self.magnet.diameter)
        self._p_env = pack_params(base, environment)
        self._sens = sensitivity_for(self.model)
        self._n = int(self.model.positions.shape[0])
        self._qp = qp_for(self._n)
        self._warm = step_solver_for(solver)
        self._solves = 0
        self._clear = np.inf

    # -- helpers ---------------------------------------------------------------------------
    def start_pose(self) -> Pose:
        """The environment's magnet pose."""
        return Pose(np.asarray(self.magnet.position, float), np.asarray(self.magnet.direction))

    def params(self, pose: Pose) -> NDArray[np.float64]:
        """The forward parameter vector (18,) with the magnet at ``pose``."""
        p = self._p_env.copy()
        p[_POS] = pose.position
        p[_MOM] = self.magnet.moment * pose.direction
        return p

    def state(self, pose: Pose, eq: Equilibrium) -> PlanState:
        """``eq`` (a converged equilibrium at ``pose``) with its derivatives and verdict."""
        p = self.params(pose)
        # the KKT values of the stability test that accepted eq, and that test, where the
        # solver that solved it (the path steps' or the cold one) kept them and they come from
        # the sensitivities' own function
        sym = self.solver.symmetry_generator(eq.x, p)
        kkt = verdict = None
        for solver in (self._warm, self.solver):
            if kkt is None and getattr(solver, "kkt_function", None) is self._sens.kkt_function:
                kkt = solver.kept_kkt(eq.x, p, eq.lam_g)
                if kkt is not None:
                    verdict = solver.kept_verdict(eq.x, p, eq.lam_g, sym)
        sens = self._sens.evaluate(eq.x, p, eq.lam_g, sym, kkt, verdict)
        eq = updated(eq, stable=sens.verdict.stable, min_eigenvalue=sens.verdict.min_eigenvalue)
        return PlanState(pose, p, eq, sens)

    @single_threaded
    def start_state(self, pose: Pose | None = None) -> PlanState:
        """The equilibrium at ``pose`` (default: the starting pose), solved from straight."""
        pose = pose or self.start_pose()
        eq = self.solver.solve(self.params(pose))
        self._solves += 1
        return self.state(pose, eq)

    def _check_start(self, st: PlanState) -> None:
        c = self.constraints
        if c.clearance(st.eq.positions, st.pose.position) < -1e-9:
            raise InputError(
                "magnet.position",
                f"the starting pose is closer than plan.min_distance = {c.min_distance:g} m "
                "to a sphere",
            )
        if not c.in_box(st.pose.position, slack=1e-9):
            raise InputError("magnet.position", "the starting pose lies outside the [plan] box")

    def _error(self, st: PlanState, target: NDArray[np.float64]) -> float:
        return float(np.linalg.norm(st.eq.tip - target))

    def _moved(self, st: PlanState, q0: Pose) -> float:
        """How far the pose is from ``q0``: the larger of |Δc|/ℓ and the turn in radians."""
        turn = float(np.arccos(np.clip(st.pose.direction @ q0.direction, -1.0, 1.0)))
        return max(float(np.linalg.norm(st.pose.position - q0.position)) / self.length, turn)

    def _objective(self, st: PlanState, target: NDArray[np.float64], q0: Pose) -> float:
        r = (st.eq.tip - target) / self.model.length_scale
        dc = (st.pose.position - q0.position) / self.length
        du = st.pose.direction - q0.direction
        return float(r @ r) + self.options.regularization * float(dc @ dc + du @ du)

    # -- one continuous step ------------------------------------------------------------------
    def _step(self, st: PlanState, pose: Pose) -> tuple[PlanState | None, str, float]:
        """The equilibrium at ``pose`` continued from ``st``.

        Returns the new state (None when the step is not continuous or not allowed), the
        reason of a refusal, and the distance between the equilibrium found and its
        first-order prediction in model lengths (inf when the solve failed).
        """
        p = self.params(pose)
        dp = p - st.p
        x_pred = st.eq.x + st.sens.dx_dp @ dp
        lam_pred = st.eq.lam_g + st.sens.dlam_dp @ dp
        pos_pred = st.sens.positions + st.sens.dpositions_dp @ dp
        if self.options.second_order:
            so = self._sens.second_order(st.sens, dp)
            x_pred = x_pred + 0.5 * so.dx2
            second = 0.5 * so.dpositions2
            pos_pred = pos_pred + second
            bend = float(np.max(np.linalg.norm(second, axis=1))) / self.model.length_scale
            if bend > self.options.jump_tol:  # beyond the predictor's reach: do not solve
                return None, f"the predicted shape curves {bend:.2g} sphere diameters", 2 * bend
        eq = self._warm.solve(
            p, x_pred, lam_pred, stability=False, escape=False, fallback=self.options.step_fallback
        )
        self._solves += 1
        if not eq.success:
            return None, f"forward solve failed ({eq.status})", np.inf
        dev = float(np.max(np.linalg.norm(eq.positions - pos_pred, axis=1)))
        dev /= self.model.length_scale
        if dev > self.options.jump_tol:
            return None, f"the shape jumps {dev:.2g} sphere diameters from its prediction", dev
        clear = self.constraints.clearance(eq.positions, pose.position)
        if clear < 0.0:
            return None, "min_distance would be violated", dev
        new = self.state(pose, eq)
        if not new.eq.stable:
            return None, "the equilibrium turns unstable", dev
        self._clear = min(self._clear, clear)
        return new, "", dev

    def _resize(self, size: float, dev: float) -> float:
        """A step size whose predictor error (quadratic in the size) is about jump_tol/2."""
        if not np.isfinite(dev):
            return 0.25 * size
        ratio = 0.5 * self.options.jump_tol / max(dev, 1e-12)
        return size * float(np.clip(np.sqrt(ratio), 0.1, 2.0))

    # -- walking a straight path ------------------------------------------------------------
    @single_threaded
    def walk(self, start: PlanState, goal: Pose) -> tuple[PlanState, bool, list[Pose]]:
        """Move the magnet from ``start`` straight to ``goal`` (centre linear, direction on the
        great circle), each equilibrium continued from the previous one.

        Returns the state reached (at ``goal`` unless the branch ended on the way), whether it
        ended (a fold: the next equilibrium is not continuous), and the poses passed.
        """
        path = [start.pose]
        st, snapped, _ = self._walk(start, goal, path)
        return st, snapped, path

    def objective(self, st: PlanState, target: Any, q0: Pose) -> float:
        """F at ``st`` for ``target`` (m) and the starting pose ``q0`` (module doc)."""
        return self._objective(st, np.asarray(target, dtype=float), q0)

    def _walk(self, st: PlanState, goal: Pose, path: list[Pose]) -> tuple[PlanState, bool, str]:
        """Move the magnet from ``st`` straight to ``goal``; returns (state, snapped, message)."""
        o = self.options
        start = st.pose
        s, h = 0.0, 1.0
        while s < 1.0 - 1e-12:
            h = min(h, 1.0 - s)
            pose = interpolate_pose(start, goal, s + h)
            dp = self.params(pose) - st.p
            move = float(np.max(np.abs(st.sens.dpositions_dp @ dp))) / self.model.length_scale
            if move > o.max_move and h > 1.0 / 1024.0:
                h *= max(0.9 * o.max_move / move, 1.0 / 64.0)
                continue
            trial, why, _ = self._step(st, pose)
            if trial is None:
                h *= 0.5
                if h < 1.0 / 1024.0:
                    return st, True, f"the branch ends on the way ({why})"
                continue
            st, s = trial, s + h
            path.append(st.pose)
            h = min(2.0 * h, 1.0)
        return st, False, "realized"
