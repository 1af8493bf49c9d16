"""Method ``"kkt"``: one NLP over the shape and the magnet pose with the forward problem's
first-order conditions as constraints, then the walk to the pose it plans."""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from ..cache import BuildCache
from ..models.base import N_PARAMS, PARAM_SLICES
from ..solve.forward import reach_box
from ..solve.ipopt import ipopt_options, nlp_status
from .base import PlannerBase
from .problem import POSE_REACH, PlanState, Pose

__all__ = ["KKTMethod", "KKTProgram", "kkt_program_for"]

_KKT_PROGRAMS: BuildCache[KKTProgram] = BuildCache()


class KKTProgram:
    """Method "kkt": one NLP over (x, c/ℓ, u, λ) with the forward KKT conditions as constraints.

    ``active`` marks the forward constraints held active (all equalities, and the inequalities
    active at the starting equilibrium); their multipliers are variables (signed for the
    inequalities), the others are zero and their constraints are kept feasible.
    """

    def __init__(self, model: Any, active: tuple[bool, ...], options: dict[str, Any]) -> None:
        t0 = time.perf_counter()
        self.model = model
        self.active = np.asarray(active, dtype=bool)
        nx = model.nx
        n_eq = model.n_eq
        act = np.flatnonzero(self.active)
        inact = np.flatnonzero(~self.active)
        d = model.length_scale
        n = int(model.positions.shape[0])
        x = ca.SX.sym("x", nx)
        cs = ca.SX.sym("c", 3)
        u = ca.SX.sym("u", 3)
        lam = ca.SX.sym("lam", act.size)
        # P = (forward parameters, target, c0/ℓ, u0, ρ, min_distance, ℓ, |m|): see solve()
        k = N_PARAMS
        par = ca.SX.sym("P", k + 3 + 3 + 3 + 4)
        p_env, target, c0s, u0 = par[:k], par[k : k + 3], par[k + 3 : k + 6], par[k + 6 : k + 9]
        rho, dmin, ell, mom = par[k + 9], par[k + 10], par[k + 11], par[k + 12]
        # the forward parameters with the magnet at the pose (c, u)
        p_expr = ca.SX(p_env)
        p_expr[PARAM_SLICES["mag_pos"]] = ell * cs
        p_expr[PARAM_SLICES["mag_mom"]] = mom * u
        fns = ca.Function(
            "forward_pieces",
            [model.x, model.p],
            [
                ca.gradient(model.objective, model.x),
                ca.jacobian(model.g, model.x),
                model.g,
                model.tip,
                model.positions,
            ],
        )
        grad_f, jac, g, tip, pos = fns(x, p_expr)
        stationarity = grad_f + ca.mtimes(jac[act.tolist(), :].T, lam)
        rel = pos - ca.repmat((ell * cs).T, n, 1)
        clear = ca.sum2(rel * rel) / d**2 - (dmin / d) ** 2
        cons = [stationarity, g[act.tolist()], ca.sumsqr(u) - 1.0]
        lbg = [np.zeros(nx), model.lbg[act], np.zeros(1)]
        ubg = [np.zeros(nx), model.lbg[act], np.zeros(1)]
        if inact.size:
            cons.append(g[inact.tolist()])
            lbg.append(model.lbg[inact])
            ubg.append(np.full(inact.size, np.inf))
        cons.append(clear)
        lbg.append(np.zeros(n))
        ubg.append(np.full(n, np.inf))
        err = (tip - target) / d
        obj = ca.sumsqr(err) + rho * (ca.sumsqr(cs - c0s) + ca.sumsqr(u - u0))
        z = ca.vertcat(x, cs, u, lam)
        self.nz = int(z.numel())
        self.nx = nx
        self.n_lam = int(act.size)
        self.lam_ineq = act >= n_eq
        self.lbg = np.concatenate(lbg)
        self.ubg = np.concatenate(ubg)
        self.solver = ca.nlpsol(
            "plan_kkt", "ipopt", {"x": z, "p": par, "f": obj, "g": ca.vertcat(*cons)}, options
        )
        self.tip = ca.Function("plan_tip", [z, par], [tip])
        self.build_time_s = time.perf_counter() - t0

    def solve(
        self,
        p_env: NDArray[np.float64],
        target: NDArray[np.float64],
        guess: tuple[NDArray[np.float64], Pose, NDArray[np.float64]],
        q0: Pose,
        rho: float,
        dmin: float,
        ell: float,
        moment: float,
        lower: NDArray[np.float64] | None,
        upper: NDArray[np.float64] | None,
    ) -> tuple[Pose, NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], int, bool, str]:
        """Solve from ``guess`` = (x, pose, multipliers of the held-active constraints).

        Returns (pose, x, tip (m), multipliers, iterations, success, status).
        """
        x_g, pose_g, lam_g = guess
        par = np.concatenate(
            [p_env, target, q0.position / ell, q0.direction, [rho, dmin, ell, moment]]
        )
        z0 = np.concatenate([x_g, pose_g.position / ell, pose_g.direction, lam_g])
        lbx = np.full(self.nz, -np.inf)
        ubx = np.full(self.nz, np.inf)
        reach = reach_box(self.model, p_env)
        if reach is not None:
            lbx[: self.nx], ubx[: self.nx] = -reach, reach
        lbx[self.nx + 3 : self.nx + 6], ubx[self.nx + 3 : self.nx + 6] = -1.5, 1.5
        cs = slice(self.nx, self.nx + 3)
        lbx[cs] = q0.position / ell - POSE_REACH
        ubx[cs] = q0.position / ell + POSE_REACH
        if lower is not None:
            lbx[cs] = np.maximum(lbx[cs], lower / ell)
        if upper is not None:
            ubx[cs] = np.minimum(ubx[cs], upper / ell)
        lam_slice = slice(self.nx + 6, self.nz)
        lam0 = z0[lam_slice]
        bound = 10.0 * (1.0 + np.max(np.abs(lam0), initial=0.0))
        lb_lam, ub_lam = np.full(self.n_lam, -bound), np.full(self.n_lam, bound)
        ub_lam[self.lam_ineq] = 0.0
        lbx[lam_slice], ubx[lam_slice] = lb_lam, ub_lam
        sol = self.solver(x0=z0, p=par, lbx=lbx, ubx=ubx, lbg=self.lbg, ubg=self.ubg)
        outcome = nlp_status(self.solver)
        z = np.asarray(sol["x"]).ravel()
        u = z[self.nx + 3 : self.nx + 6]
        pose = Pose(ell * z[self.nx : self.nx + 3], u / np.linalg.norm(u))
        tip = np.asarray(self.tip(z, par)).ravel()
        return (
            pose,
            z[: self.nx],
            tip,
            z[lam_slice],
            outcome.iterations,
            outcome.success,
            outcome.status,
        )


def kkt_program_for(model: Any, active: tuple[bool, ...], max_iter: int) -> KKTProgram:
    """The KKT program of ``model`` holding ``active`` active (built once per model)."""

    def build() -> KKTProgram:
        opts = ipopt_options(1e-10, max_iter, mu_strategy="adaptive")
        return KKTProgram(model, active, opts)

    return _KKT_PROGRAMS.of(model, build, active, max_iter)


class KKTMethod(PlannerBase):
    """Method ``"kkt"``: one NLP over shape and pose, then the walk to its pose."""

    # -- method "kkt" -------------------------------------------------------------------------
    def _plan_kkt(
        self, start: PlanState, target: NDArray[np.float64], q0: Pose, path: list[Pose]
    ) -> tuple[PlanState, NDArray[np.float64], int, bool, bool, str]:
        """The KKT NLP, then the walk to its pose.

        When the NLP does not converge for the whole move of the tip, the tip target is moved
        in pieces along the straight line from the start tip (each NLP started from the
        previous one's solution, pieces halved down to 1/4); the realization then walks
        through every piece's pose. Returns (state, planned tip, iterations, snapped,
        realized as planned, message).
        """
        o, c = self.options, self.constraints
        active = tuple(bool(v) for v in start.sens.verdict.active)
        program = kkt_program_for(self.model, active, o.kkt_max_iter)
        guess = (start.eq.x, start.pose, start.eq.lam_g[np.asarray(active)])
        tip0 = start.eq.tip
        plans: list[tuple[Pose, NDArray[np.float64]]] = []
        planned_tip = tip0
        done, h, iterations = 0.0, 1.0, 0
        ok, status = True, ""
        while done < 1.0 - 1e-12:
            s_try = min(1.0, done + h)
            goal = tip0 + s_try * (target - tip0)
            pose, x, tip, lam, its, ok, status = program.solve(
                self._p_env,
                goal,
                guess,
                q0,
                o.regularization,
                c.min_distance,
                self.length,
                self.magnet.moment,
                c.lower,
                c.upper,
            )
            iterations += its
            if not ok:
                h *= 0.5
                if h < 0.25:
                    break
                continue
            plans.append((pose, x))
            guess, done, planned_tip = (x, pose, lam), s_try, tip
            h = min(2.0 * h, 1.0 - done) if done < 1.0 else h
        if not ok:
            return start, planned_tip, iterations, False, False, f"the KKT NLP: {status}"
        pose, x = plans[-1]
        lam_full = np.zeros(self.model.g.numel())
        lam_full[np.asarray(active)] = guess[2]
        p_plan = self.params(pose)
        verdict = self._sens.evaluate(
            x, p_plan, lam_full, self.solver.symmetry_generator(x, p_plan)
        ).verdict
        if not verdict.stable:
            message = "the planned equilibrium is not stable (a saddle of the energy)"
            return start, planned_tip, iterations, False, False, message
        st = start
        for pose, x in plans:
            st, snap, message = self._walk(st, pose, path)
            if snap:
                return st, planned_tip, iterations, True, False, message
            if float(np.max(np.abs(st.eq.x - x))) > o.jump_tol:
                message = "realized on another branch than planned"
                return st, planned_tip, iterations, False, False, message
        pieces = f" in {len(plans)} pieces" if len(plans) > 1 else ""
        return st, planned_tip, iterations, False, True, f"planned{pieces} and realized"
