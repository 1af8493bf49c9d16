"""Method ``"outer"``: trust-region Gauss-Newton over the magnet pose around warm-started
forward solves, with restarts from seed poses."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..models.base import PARAM_SLICES
from ..solve.ipopt import nlp_status
from .base import PlannerBase
from .blocks import tangent_basis
from .problem import PlanState, Pose

__all__ = ["OuterMethod"]

_POS, _MOM = PARAM_SLICES["mag_pos"], PARAM_SLICES["mag_mom"]
_BIG = 1e20  # "no bound" for the QP
_MIN_RADIUS, _MAX_RADIUS = 1e-6, 2.0  # trust radii of the outer iteration (ℓ and radians)
_STALL_STEPS, _STALL_DECREASE = 8, 0.02  # stop when 8 accepted steps lower F by less than 2 %


class OuterMethod(PlannerBase):
    """Method ``"outer"``: the trust-region Gauss-Newton iteration over the pose and its
    restarts along other paths (:mod:`magchain.plan`)."""

    # -- the outer (implicit-function) iteration ----------------------------------------------
    def _pose_step(
        self,
        st: PlanState,
        target: NDArray[np.float64],
        q0: Pose,
        radius: float,
        damping: float,
    ) -> tuple[NDArray[np.float64] | None, float, float, NDArray[np.float64]]:
        """The step (δc/ℓ, a, b) within ``radius``: the step, the decrease of F its model
        predicts, the decrease the Gauss-Newton (linear) model predicts for the QP step, and
        the tangent basis of the direction."""
        o, c = self.options, self.constraints
        d, ell, rho, n = self.model.length_scale, self.length, o.regularization, self._n
        u = st.pose.direction
        tang = np.column_stack(tangent_basis(u))  # (3, 2): u' = normalize(u + tang @ (a, b))
        mom = self.magnet.moment
        s_dp = st.sens
        jt = np.hstack([s_dp.dtip_dp[:, _POS] * ell, s_dp.dtip_dp[:, _MOM] @ tang * mom]) / d
        jp = np.concatenate(
            [s_dp.dpositions_dp[:, :, _POS] * ell, s_dp.dpositions_dp[:, :, _MOM] @ tang * mom],
            axis=2,
        )  # (n, 3, 5): m per scaled pose unit
        r = (st.eq.tip - target) / d
        zeta = np.concatenate([(st.pose.position - q0.position) / ell, tang.T @ (u - q0.direction)])
        hess = jt.T @ jt + (rho + damping) * np.eye(5)
        grad = jt.T @ r + rho * zeta
        rel = st.eq.positions - st.pose.position
        dist = np.linalg.norm(rel, axis=1)
        nrm = rel / dist[:, None]
        jd = np.einsum("ik,ikj->ij", nrm, jp)  # d|p_i − c| = n_iᵀ(dp_i − dc)
        jd[:, :3] -= nrm * ell
        a = np.vstack([jd / d, jp[1:].reshape(-1, 5) / d])
        lba = np.concatenate(
            [(c.min_distance - dist) / d + 1e-6, np.full(3 * (n - 1), -o.max_move)]
        )
        uba = np.concatenate([np.full(n, _BIG), np.full(3 * (n - 1), o.max_move)])
        lbx, ubx = np.full(5, -radius), np.full(5, radius)
        if c.lower is not None:
            lbx[:3] = np.minimum(np.maximum(lbx[:3], (c.lower - st.pose.position) / ell), 0.0)
        if c.upper is not None:
            ubx[:3] = np.maximum(np.minimum(ubx[:3], (c.upper - st.pose.position) / ell), 0.0)
        sol = self._qp(h=hess, g=grad, a=a, lba=lba, uba=uba, lbx=lbx, ubx=ubx)
        if not nlp_status(self._qp).success:
            return None, 0.0, 0.0, tang

        def decrease(step: NDArray[np.float64], r2: NDArray[np.float64]) -> float:
            # model of F: |r + Jδ + ½ r''|² + ρ|ζ + δ|², against F = |r|² + ρ|ζ|²
            res, z = r + jt @ step + 0.5 * r2, zeta + step
            return float(r @ r - res @ res) + rho * float(zeta @ zeta - z @ z)

        v = np.asarray(sol["x"]).ravel()
        pred = pred_lin = decrease(v, np.zeros(3))
        if o.geodesic and pred > 0.0:
            # δ = v + ½a with a = −(JᵀJ + μ)⁻¹Jᵀr''(v, v): the model residual r + Jv + ½(r'' + Ja)
            # loses the part of the tip path's curvature J can undo; used while the
            # acceleration is modest, 2|a| <= 0.75|v| (Transtrum & Sethna 2012)
            r2 = self._tip_curvature(st, v, tang) / d
            pred = decrease(v, r2)
            try:
                acc = -np.linalg.solve(hess, jt.T @ r2)
            except np.linalg.LinAlgError:  # a singular Gauss–Newton matrix: no correction
                return v, pred, pred_lin, tang
            if 2.0 * np.linalg.norm(acc) <= 0.75 * np.linalg.norm(v):
                geo = np.clip(v + 0.5 * acc, lbx, ubx)
                pred_geo = decrease(geo, r2)
                if pred_geo > pred:
                    return geo, pred_geo, pred_lin, tang
        return v, pred, pred_lin, tang

    def _tip_curvature(
        self, st: PlanState, v: NDArray[np.float64], tang: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """d²tip/ds² (m) along the pose path c + sℓv_c, normalize(u + s·tang·v_ab) at s = 0."""
        u, mom = st.pose.direction, self.magnet.moment
        t = tang @ v[3:]
        dp = np.zeros_like(st.p)
        dp[_POS] = self.length * v[:3]
        dp[_MOM] = mom * t
        ddp = np.zeros_like(st.p)
        ddp[_MOM] = -mom * float(t @ t) * u  # normalize(u + s t)'' at s = 0, t ⊥ u
        return self._sens.second_order(st.sens, dp, ddp).dtip2

    def _outer(
        self,
        st: PlanState,
        target: NDArray[np.float64],
        q0: Pose,
        path: list[Pose],
        max_iter: int,
    ) -> tuple[PlanState, int, str]:
        """Trust-region Gauss-Newton from ``st``; returns (state, iterations, message)."""
        o, c = self.options, self.constraints
        radius = o.trust_radius
        f = self._objective(st, target, q0)
        history = [f]
        near = o.converge_fraction * c.tolerance
        polish = -1  # nearest-pose iterations left once the tip is on target (-1: not yet)
        for it in range(max_iter + 1):
            if polish < 0 and self._error(st, target) <= near:
                if o.nearest_iter == 0 or o.regularization == 0.0 or self._moved(st, q0) < 0.25:
                    return st, it, "converged"  # a short move is nearest to first order
                polish = o.nearest_iter
            if polish == 0:
                return st, it, "converged (nearest pose)"
            if it == max_iter:
                break
            damping = 0.0 if polish > 0 else o.damping
            step, pred, pred_lin, tang = self._pose_step(st, target, q0, radius, damping)
            if polish > 0:
                polish -= 1
            if step is None:
                radius *= 0.25
                if radius < _MIN_RADIUS:
                    return st, it + 1, "no feasible step within the constraints"
                continue
            if pred_lin <= 1e-14 + 1e-10 * f:
                if polish >= 0:
                    return st, it + 1, "converged (nearest pose)"
                return st, it + 1, "stationary: no descent within the constraints"
            if pred <= 0.0:
                radius *= 0.25
                if radius < _MIN_RADIUS:
                    return st, it + 1, "the tip error's curvature allows no descent"
                continue
            centre = st.pose.position + self.length * step[:3]
            if c.lower is not None:
                centre = np.maximum(centre, c.lower)
            if c.upper is not None:
                centre = np.minimum(centre, c.upper)
            u = st.pose.direction + tang @ step[3:]
            trial, why, dev = self._step(st, Pose(centre, u / np.linalg.norm(u)))
            f_new = self._objective(trial, target, q0) if trial is not None else np.inf
            ratio = (f - f_new) / pred
            size = float(np.max(np.abs(step)))
            if polish >= 0 and trial is not None and self._error(trial, target) > near:
                trial = None  # the nearest-pose search keeps the tip on target
            if trial is None or ratio < 1e-4:
                radius = min(self._resize(size, dev), 0.5 * size) if trial is None else 0.25 * size
                if radius < _MIN_RADIUS:
                    reason = why or "no further decrease"
                    return st, it + 1, f"the branch cannot be continued ({reason})"
                continue
            if polish >= 0 and f - f_new < 1e-3 * f:
                st, f = trial, f_new
                path.append(st.pose)
                return st, it + 1, "converged (nearest pose)"
            st, f = trial, f_new
            path.append(st.pose)
            history.append(f)
            if (
                len(history) > _STALL_STEPS
                and f > (1.0 - _STALL_DECREASE) * history[-_STALL_STEPS - 1]
            ):
                if self._error(st, target) > c.tolerance:
                    return st, it + 1, "stalled: the tip error no longer decreases"
            if ratio > 0.75 and size > 0.9 * radius:
                radius = min(self._resize(size, dev), 2.0 * radius, _MAX_RADIUS)
            elif ratio < 0.25:
                radius = 0.5 * size
        return st, max_iter, "iteration limit"

    # -- other paths ------------------------------------------------------------------------
    def seeds(self, target: NDArray[np.float64]) -> list[Pose]:
        """Poses from which the field at the base points along the target direction t̂.

        At the starting distance R from the base and at 0.75 R: in front (the base on the
        magnet's axis, dipole along t̂), beside the chain on the side gravity pulls it to and
        on the opposite side (the base on the magnet's equator, dipole along −t̂), and behind
        (on the axis again). Poses outside the ``[plan]`` box are moved into it; poses too
        close to the chain (min_distance plus the chain's reach) are dropped.
        """
        b = np.asarray(self.base.position, dtype=float)
        t = np.asarray(target, dtype=float) - b
        if not np.linalg.norm(t) > 0.0:
            return []
        t /= np.linalg.norm(t)
        g = self.environment.gravity_vector
        side = g - (g @ t) * t
        if not np.linalg.norm(side) > 1e-9 * max(float(np.linalg.norm(g)), 1.0):
            side = tangent_basis(t)[0]
        side /= np.linalg.norm(side)
        radius = float(np.linalg.norm(np.asarray(self.magnet.position) - b))
        blocks = self.model.initial(self._p_env).reshape(-1, 3)
        reach = float(np.max(np.linalg.norm(blocks, axis=1))) * self.model.length_scale
        c = self.constraints
        out: list[Pose] = []
        for r in (radius, 0.75 * radius):
            for where, direction in ((t, t), (side, -t), (-side, -t), (-t, t)):
                centre = b + r * where
                if c.lower is not None:
                    centre = np.maximum(centre, c.lower)
                if c.upper is not None:
                    centre = np.minimum(centre, c.upper)
                if np.linalg.norm(centre - b) >= c.min_distance + reach:
                    out.append(Pose(centre, direction))
        return out

    def _restart(
        self,
        start: PlanState,
        target: NDArray[np.float64],
        q0: Pose,
        best: PlanState,
        best_path: list[Pose],
        message: str,
    ) -> tuple[PlanState, list[Pose], int, str]:
        """Other paths: walk from the start to each of :meth:`seeds`, then outer iterations
        from wherever the walk got; keep the lowest tip error."""
        tol = self.constraints.tolerance
        iterations = 0
        for k, seed in enumerate(self.seeds(target)[: self.options.restarts]):
            path = [start.pose]
            st, _, _ = self._walk(start, seed, path)
            st, its, msg = self._outer(st, target, q0, path, self.options.max_iter)
            iterations += its
            if self._error(st, target) < self._error(best, target):
                best, best_path, message = st, path, f"via seed pose {k + 1}: {msg}"
            if self._error(best, target) <= tol:
                break
        return best, best_path, iterations, message
